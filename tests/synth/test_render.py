"""The Rust renderer (`bevloc._core.Scene`) against numpy references: camera depth on flat and
tilted planes, terrain heights, image orientation, the ortho view's north-up layout, and typed
errors for bad input."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bevloc import errors
from bevloc._core import Scene
from reference.render import bilinear_height, look_at, plane_depth

W, H = 96, 64
K = np.array([[80.0, 0.0, (W - 1) / 2], [0.0, 80.0, (H - 1) / 2], [0.0, 0.0, 1.0]])


def plane_raster(a: float, b: float, c: float, n: int = 120, res: float = 1.0) -> np.ndarray:
    """North-up height raster of the plane z = a x + b y + c."""
    r, col = np.mgrid[0:n, 0:n]
    x = (col + 0.5) * res
    y = (n - r - 0.5) * res
    return (a * x + b * y + c).astype(np.float32)


def make_scene(height: np.ndarray, objects: np.ndarray | None = None, res: float = 1.0, **kw) -> Scene:
    albedo = np.full((8, 8, 3), 120, np.uint8)
    extent = height.shape[1] * res / 8
    objs = np.zeros((0, 12), np.float32) if objects is None else np.asarray(objects, np.float32)
    return Scene(height, res, albedo, extent, objs, **kw)


def tree(x: float, y: float, z: float = 0.0, a: float = 2.0, b: float = 2.0, h: float = 4.0, p1: float = 0.0) -> list[float]:
    return [0, x, y, z, a, b, h, 0.2, 0.45, 0.15, 0.3, p1]


def inside(T: np.ndarray, depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Pixels whose plane hit lies inside [lo, hi]^2 (the raster's interior)."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T @ T[:3, :3].T
    p = T[:3, 3] + rays * np.where(np.isfinite(depth), depth, 0)[..., None]
    return np.isfinite(depth) & (p[..., 0] > lo) & (p[..., 0] < hi) & (p[..., 1] > lo) & (p[..., 1] < hi)


@pytest.mark.parametrize("coef", [(0.0, 0.0, 1.5), (0.04, -0.03, 2.0), (-0.08, 0.05, -1.0)])
def test_camera_depth_matches_the_analytic_plane(coef):
    a, b, c = coef
    scene = make_scene(plane_raster(a, b, c))
    T = look_at([60.0, 25.0, a * 60 + b * 25 + c + 4.0], yaw=np.radians(80), pitch=np.radians(15))
    rgb, depth = scene.render_camera(T, K, W, H, max_range=150.0)
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    assert depth.shape == (H, W) and depth.dtype == np.float32
    want = plane_depth(T, K, W, H, a, b, c)
    ok = inside(T, want, 1.0, 119.0) & (want < 100.0)
    assert ok.sum() > W * H // 3
    np.testing.assert_allclose(depth[ok], want[ok], rtol=1e-5, atol=1e-4)
    # Rays that never meet the plane see the sky.
    assert np.all(np.isinf(depth[np.isinf(want)]))


@settings(max_examples=25, deadline=None)
@given(
    a=st.floats(-0.1, 0.1), b=st.floats(-0.1, 0.1), yaw=st.floats(-np.pi, np.pi),
    pitch=st.floats(0.05, 0.6), eye_h=st.floats(0.5, 10.0),
)
def test_plane_depth_property(a, b, yaw, pitch, eye_h):
    scene = make_scene(plane_raster(a, b, 0.0))
    T = look_at([60.0, 60.0, a * 60 + b * 60 + eye_h], yaw=yaw, pitch=pitch)
    _, depth = scene.render_camera(T, K, W, H, max_range=200.0)
    want = plane_depth(T, K, W, H, a, b, 0.0)
    ok = inside(T, want, 1.0, 119.0)
    np.testing.assert_allclose(depth[ok], want[ok], rtol=1e-5, atol=1e-4)


def test_height_at_matches_numpy_bilinear():
    rng = np.random.default_rng(3)
    height = rng.normal(0, 3, (37, 53)).astype(np.float32)
    scene = make_scene(height, res=2.0)
    xy = np.column_stack([rng.uniform(-10, 120, 500), rng.uniform(-10, 85, 500)])
    got = scene.height_at(xy)
    assert got.shape == (500,) and got.dtype == np.float32
    np.testing.assert_allclose(got, bilinear_height(height, 2.0, xy), atol=1e-4)
    # Non-contiguous input is read through its strides.
    np.testing.assert_array_equal(scene.height_at(np.asfortranarray(xy)), got)
    assert scene.extent == (106.0, 74.0)


def test_an_object_east_of_a_north_facing_camera_is_on_the_right():
    scene = make_scene(plane_raster(0, 0, 0), np.array([tree(68.0, 60.0)]))
    T = look_at([60.0, 40.0, 1.5], yaw=np.pi / 2)  # looking north; east is to the right
    _, depth = scene.render_camera(T, K, W, H)
    hit_cols = np.where(np.isfinite(depth[: H // 2 + 1]).any(axis=0))[0]  # above the ground
    assert hit_cols.size and hit_cols.min() > W // 2
    # The trunk's centre column: u = cx + f * 8 / 20, its depth 20 - 0.3.
    u = int(round((W - 1) / 2 + 80 * 8 / 20))
    assert abs(depth[(H - 1) // 2, u] - 19.7) < 0.05


def test_ortho_is_north_up():
    # A red roof in the north-east, a tree in the south-west.
    objects = np.array([[2, 90, 90, 0, 6, 6, 4, 0.9, 0.1, 0.1, 0, 0], tree(30, 30, a=5, b=3)], np.float32)
    scene = make_scene(plane_raster(0, 0, 0), objects)
    img = scene.render_ortho(0.0, 120.0, 120, 120, 1.0)
    assert img.shape == (120, 120, 3) and img.dtype == np.uint8
    red = (img[..., 0] > 2 * img[..., 1].astype(int)) & (img[..., 0] > 100)
    rows, cols = np.nonzero(red)
    # Pixel (r, c) centre at x = c + 0.5, y = 120 - r - 0.5: the roof spans x, y in [84, 96].
    assert rows.min() == 24 and rows.max() == 35 and cols.min() == 84 and cols.max() == 95
    green = img[..., 1] > 1.5 * img[..., 0].astype(int)
    gr, gc = np.nonzero(green)
    assert abs(gr.mean() - 90) < 2 and abs(gc.mean() - 30) < 2
    # A window shifted east by 10 m shows the roof 10 px further left.
    img2 = scene.render_ortho(10.0, 120.0, 120, 120, 1.0)
    np.testing.assert_array_equal(img2[:, :110], img[:, 10:])


def test_renders_are_deterministic_and_thread_safe():
    rng = np.random.default_rng(0)
    objs = np.array([tree(x, y, p1=0.8) for x, y in rng.uniform(10, 110, (60, 2))], np.float32)
    scene = make_scene(plane_raster(0.02, 0.01, 0), objs, sun_dir=[0.3, -0.4, np.sqrt(1 - 0.25)])
    T = look_at([60.0, 5.0, 3.0], yaw=np.pi / 2, pitch=0.1)
    first, _ = scene.render_camera(T, K, W, H)
    results: list[np.ndarray] = []
    threads = [threading.Thread(target=lambda: results.append(scene.render_camera(T, K, W, H)[0])) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 3 and all(np.array_equal(r, first) for r in results)
    # Removing one tree leaves the others' appearance unchanged (texture keyed on position).
    scene2 = make_scene(plane_raster(0.02, 0.01, 0), objs[1:], sun_dir=[0.3, -0.4, np.sqrt(1 - 0.25)])
    a = scene.render_ortho(0, 120, 120, 120, 1.0)
    b = scene2.render_ortho(0, 120, 120, 120, 1.0)
    x0, y0 = objs[0, 1], objs[0, 2]
    far = np.hypot(np.arange(120)[None, :] + 0.5 - x0, 120 - np.arange(120)[:, None] - 0.5 - y0) > 12
    np.testing.assert_array_equal(a[far], b[far])


def test_shadow_raster_darkens_the_ground():
    height = plane_raster(0, 0, 0)
    shadow = np.ones((60, 60), np.float32)
    shadow[:, :30] = 0.0  # the western half in shadow
    scene = make_scene(height, shadow=shadow, shadow_res=2.0)
    img = scene.render_ortho(0.0, 120.0, 120, 120, 1.0).astype(int)
    assert img[:, :55].mean() < 0.7 * img[:, 65:].mean()


def test_bad_inputs_raise_typed_errors():
    h = plane_raster(0, 0, 0)
    albedo = np.zeros((8, 8, 3), np.uint8)
    none = np.zeros((0, 12), np.float32)
    with pytest.raises(errors.DtypeError, match="height"):
        Scene(h.astype(np.float64), 1.0, albedo, 15.0, none)
    with pytest.raises(errors.ShapeError, match=r"albedo: expected shape \(Ha, Wa, 3\), got \(8, 8, 4\)"):
        Scene(h, 1.0, np.zeros((8, 8, 4), np.uint8), 15.0, none)
    with pytest.raises(errors.ShapeError, match="objects"):
        Scene(h, 1.0, albedo, 15.0, np.zeros((3, 11), np.float32))
    with pytest.raises(errors.InvalidValueError, match="height_res"):
        Scene(h, 0.0, albedo, 15.0, none)
    with pytest.raises(errors.InvalidValueError, match="albedo_res"):
        Scene(h, 1.0, albedo, -1.0, none)
    bad = np.array([tree(5, 5)], np.float32)
    bad[0, 4] = np.nan
    with pytest.raises(errors.InvalidValueError, match="objects: row 0: column 4 is not finite"):
        Scene(h, 1.0, albedo, 15.0, bad)
    bad = np.array([tree(5, 5), tree(9, 9)], np.float32)
    bad[1, 0] = 7
    with pytest.raises(errors.InvalidValueError, match="objects: row 1: kind"):
        Scene(h, 1.0, albedo, 15.0, bad)
    nan_h = h.copy()
    nan_h[3, 4] = np.nan
    with pytest.raises(errors.InvalidValueError, match=r"height: must be finite, got NaN at \[3, 4\]"):
        Scene(nan_h, 1.0, albedo, 15.0, none)
    with pytest.raises(errors.EmptyInputError, match="height"):
        Scene(np.zeros((0, 5), np.float32), 1.0, albedo, 15.0, none)
    with pytest.raises(errors.InvalidValueError, match="sun_dir"):
        Scene(h, 1.0, albedo, 15.0, none, sun_dir=[0.0, 0.0, 2.0])
    with pytest.raises(errors.ShapeError, match="sky"):
        Scene(h, 1.0, albedo, 15.0, none, sky=[0.5, 0.5])
    with pytest.raises(errors.InvalidValueError, match="shadow"):
        Scene(h, 1.0, albedo, 15.0, none, shadow=np.full((4, 4), 1.5, np.float32))

    scene = make_scene(h)
    T = look_at([10.0, 10.0, 2.0], 0.0)
    with pytest.raises(errors.ShapeError, match="T_world_cam"):
        scene.render_camera(T[:3], K, W, H)
    with pytest.raises(errors.DtypeError, match="K"):
        scene.render_camera(T, K.astype(np.float32), W, H)
    sheared = T.copy()
    sheared[0, 1] += 0.2
    with pytest.raises(errors.InvalidValueError, match="T_world_cam"):
        scene.render_camera(sheared, K, W, H)
    with pytest.raises(errors.InvalidValueError, match="width"):
        scene.render_camera(T, K, 0, H)
    with pytest.raises(errors.InvalidValueError, match="max_range"):
        scene.render_camera(T, K, W, H, max_range=0.0)
    with pytest.raises(errors.InvalidValueError, match="resolution"):
        scene.render_ortho(0.0, 10.0, 4, 4, 0.0)
    with pytest.raises(errors.ShapeError, match="xy"):
        scene.height_at(np.zeros((3, 3)))
    with pytest.raises(errors.InvalidValueError, match="xy"):
        scene.height_at(np.array([[np.nan, 1.0]]))
