"""``bevloc.reference`` (plain numpy/OpenCV) computes what the classical pipeline on ``_core`` does.

Tolerances: the lifting uses the kernel's float32 points and float64 voxel arithmetic, so voxels
and occupancy are identical and colours agree to the rounding of the float64 sums (1e-6). Warps
and crops are bilinear in float32 on both sides (OpenCV's weights vs the kernel's): 1e-5 on
values in [0, 1]. The NCC volumes come from two float32 FFTs (the kernel's, ``cv2.dft``) combined
in float64; they agree to about 3e-7, checked at 1e-5, with the same ``-inf`` cells. The softmax
at T = 0.02 multiplies those differences by 50 inside an exponent, so registrations are compared
at 1e-3 m / 1e-5 rad (measured: under 1e-5 m) and covariances at 1e-3 relative.
"""

from __future__ import annotations

import math
import types

import cv2
import numpy as np
import pytest

from bevloc import _core, geometry
from bevloc.demo import demo_poses
from bevloc.demo_scene import Camera, render
from bevloc.errors import OutOfBoundsError
from bevloc.grid import GridSpec
from bevloc.maps import AerialMap
from bevloc.maps.tiling import extract_chips
from bevloc.matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from bevloc.matching.volume import DenseScanConfig, dense_scan, volume_stats
from bevloc.reference import (
    ReferenceLocalBev,
    ReferenceMatcher,
    lift_colour_bev,
    ncc_volume,
    relative_poses,
    target_crop,
    warp_bev,
)
from bevloc.reference import volume_stats as ref_volume_stats
from bevloc.types import Estimate

GRID = GridSpec(voxel_size=(0.3, 0.3, 3.0), shape=(64, 64, 3))
CAMERA = Camera(width=160, height=120, focal=80.0)


def kernel_colour_bev(rgb, depth, K, T, grid, stride, min_depth, max_depth):
    """What ``LocalBev`` lifts: features (r, g, b, 1) through ``geometry.lift_bev``."""
    s = stride
    h, w = depth.shape
    small = rgb[s // 2 : (h // s) * s : s, s // 2 : (w // s) * s : s].astype(np.float32) / 255.0
    feats = np.concatenate([small.transpose(2, 0, 1), np.ones((1, *small.shape[:2]), np.float32)])
    return geometry.lift_bev(np.ascontiguousarray(feats), depth, K, T, grid, stride=s, min_depth=min_depth, max_depth=max_depth)


def textured_map(seed: int = 0, size: int = 500, nodata_band: bool = False) -> AerialMap:
    """Smooth multi-scale colour texture at 0.3 m/px (that of tests/matching/test_classical.py)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3), np.float32)
    for scale, amp in ((64, 1.0), (16, 0.6), (4, 0.3)):
        n = rng.random((size // scale + 2, size // scale + 2, 3)).astype(np.float32)
        img += amp * cv2.resize(n, (size, size), interpolation=cv2.INTER_CUBIC)[:size, :size]
    img = (255 * (img - img.min()) / (img.max() - img.min())).astype(np.uint8)
    valid = None
    if nodata_band:
        valid = np.ones((size, size), bool)
        valid[:, 200:230] = False
    return AerialMap(image=img, resolution=0.3, top_left=(500000.0, 4480000.0 + size * 0.3), valid=valid)


@pytest.mark.parametrize(("stride", "depth_range", "skew"), [(1, (0.0, math.inf), 0.0), (2, (2.5, 25.0), 0.0), (3, (1.0, 12.0), 3.0)])
def test_lift_matches_the_kernel(stride, depth_range, skew):
    rgb, depth = render(CAMERA, pose=(0.3, -0.2, 0.1))
    K = CAMERA.K()
    K[0, 1] = skew
    T = CAMERA.T_base_cam()
    ref = lift_colour_bev(rgb, depth, K, T, GRID, stride, *depth_range)
    bev, occupied = kernel_colour_bev(rgb, depth, K, T, GRID, stride, *depth_range)
    assert ref.shape == (*GRID.bev_shape, 4) and ref.dtype == np.float32
    np.testing.assert_array_equal(ref[..., 3] > 0, occupied)
    assert 100 < occupied.sum() < occupied.size  # the frame lands partly in the grid
    np.testing.assert_allclose(ref.transpose(2, 0, 1), bev, rtol=0, atol=1e-6)


def test_window_matches_local_bev():
    """Frames along a turning drive, more than the window holds: the same frames are kept and
    rendered into the newest body frame alike."""
    cfg = ClassicalConfig(grid=GRID, window_frames=4, stride=2, min_depth=0.5, max_depth=20.0)
    rust, ref = LocalBev(cfg, min_frames=3), ReferenceLocalBev(cfg, min_frames=3)
    K, T = CAMERA.K(), CAMERA.T_base_cam()
    for k, pose in enumerate(demo_poses(7)):
        rgb, depth = render(CAMERA, pose=tuple(pose), seed=k)
        rust.add_images(rgb, depth, K, T, pose)
        ref.add_images(rgb, depth, K, T, pose)
        assert ref.ready() == rust.ready() == (k >= 2)
    assert len(ref) == len(rust) == 4
    (c1, w1), (c2, w2) = rust.render(), ref.render()
    assert c2.shape == (3, *GRID.bev_shape) and w2.shape == GRID.bev_shape
    assert (w1 > 0).sum() > 500
    np.testing.assert_allclose(w2, w1, rtol=0, atol=1e-5)
    np.testing.assert_allclose(c2, c1, rtol=0, atol=1e-5)


def test_warp_and_relative_poses_match_the_kernels():
    grid = GridSpec(voxel_size=(0.3, 0.4, 3.0), shape=(40, 52, 2))  # anisotropic, not square
    rng = np.random.default_rng(3)
    bev = rng.random((40, 52, 4)).astype(np.float32)
    for T in ([0.0, 0.0, 0.0], [0.37, -1.2, 0.3], [5.0, 3.0, math.pi / 2], [-2.0, 0.5, -3.0], [100.0, 0.0, 0.0]):
        want = geometry.warp_bev(np.ascontiguousarray(bev.transpose(2, 0, 1)), T, grid)
        np.testing.assert_allclose(warp_bev(bev, T, grid).transpose(2, 0, 1), want, rtol=0, atol=1e-5)
    poses = np.array([[0.0, 0.0, 3.1], [1.0, 2.0, -3.1], [4.0, -1.0, 0.5], [3.0, 3.0, -2.9]])
    got, want = relative_poses(poses), geometry.relative_poses(poses)
    np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (got[:, 2] - want[:, 2]))), 0.0, atol=1e-12)


@pytest.mark.parametrize("cell", [0.3, 0.6, 0.15])
def test_target_crop_matches_extract_chips(cell):
    """Interior, across the map's edge and over a nodata band, at and off the map's resolution."""
    m = textured_map(nodata_band=True)
    for px in ([250.0, 250.0], [20.3, 480.6], [215.2, 100.7]):
        xy = m.pixel_to_world(np.array([px]))[0]
        chips = extract_chips(m, xy[None], [0.0], 81, chip_resolution=cell)
        want = chips.images[0][..., :3].transpose(2, 0, 1) / 255.0
        colour, valid = target_crop(m, xy, 81, cell)
        np.testing.assert_array_equal(valid > 0, chips.valid[0])
        assert 0 < valid.sum() <= valid.size
        np.testing.assert_allclose(colour, want, rtol=0, atol=1e-5)
    with pytest.raises(OutOfBoundsError):
        target_crop(m, np.array(m.bounds[:2]) - 10.0, 81, 0.3)


def _smooth(rng, c: int, h: int, w: int) -> np.ndarray:
    n = rng.random((c, h // 4 + 2, w // 4 + 2)).astype(np.float32)
    return np.stack([cv2.resize(x, (w, h), interpolation=cv2.INTER_CUBIC) for x in n])


@pytest.mark.parametrize(("side", "target", "min_overlap"), [(21, (40, 47), 0.5), (32, (70, 64), 0.3)])
def test_ncc_volume_matches_dense_scan(side, target, min_overlap):
    """Yaws in every quadrant and on the quarter-turn boundaries, soft template weights with holes,
    a target whose invalid band makes some offsets -inf, and a flat template (scores 0)."""
    rng = np.random.default_rng(side)
    tmpl = _smooth(rng, 3, side, side)
    tmask = ((rng.random((side, side)) > 0.3) * rng.random((side, side))).astype(np.float32)
    x = _smooth(rng, 3, *target)
    xmask = (rng.random(target) > 0.1).astype(np.float32)
    xmask[: target[0] // 2 + 4] = 0.0
    yaws = np.array([0.0, 0.3, -0.7, math.pi / 4, -math.pi / 4, math.pi / 2, 2.5, math.pi, -2.0])
    want = dense_scan(tmpl, tmask, x, xmask, yaws, DenseScanConfig(min_overlap=min_overlap))
    got = ncc_volume(tmpl, tmask, x, xmask, yaws, min_overlap)
    assert got.shape == want.shape and got.dtype == np.float32
    np.testing.assert_array_equal(np.isneginf(got), np.isneginf(want))
    finite = np.isfinite(want)
    assert 0.1 < finite.mean() < 0.9
    np.testing.assert_allclose(got[finite], want[finite], rtol=0, atol=1e-5)
    flat = np.full_like(tmpl, 0.4)
    got_flat = ncc_volume(flat, tmask, x, xmask, yaws[:3], min_overlap)
    want_flat = dense_scan(flat, tmask, x, xmask, yaws[:3], DenseScanConfig(min_overlap=min_overlap))
    np.testing.assert_array_equal(got_flat, want_flat)
    assert set(np.unique(got_flat[np.isfinite(got_flat)])) == {0.0}


@pytest.mark.parametrize("temperature", [0.02, 1.0])
def test_volume_stats_matches_the_kernel(temperature):
    """Scores with -inf holes and exact ties (quantised), yaws straddling +-pi."""
    rng = np.random.default_rng(5)
    scores = (np.round(rng.random((5, 30, 26)) * 20) / 20).astype(np.float32)
    scores[:, :4] = -np.inf
    scores[2, 10:14, 5:9] = 1.0  # a plateau: a tie across yaws and positions
    xs, ys = 100.0 + 0.3 * np.arange(30), -50.0 + 0.3 * np.arange(26)
    yaws = np.array([3.0, 3.1, -3.13, -3.05, -2.95])
    got = ref_volume_stats(scores, xs, ys, yaws, temperature, top_k=8, nms_radius=3)
    want = volume_stats(scores, xs, ys, yaws, temperature, top_k=8, nms_radius=3)
    for name in ("prob", "mean", "cov", "yaw_marginal", "xy_marginal", "peak_xyyaw", "peak_prob"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-9, atol=1e-12, err_msg=name)
    assert got.yaw_mean == pytest.approx(want.yaw_mean, abs=1e-12)
    assert got.yaw_var == pytest.approx(want.yaw_var, rel=1e-9)
    np.testing.assert_array_equal(got.peak_index, want.peak_index)
    np.testing.assert_array_equal(got.peak_score, want.peak_score)
    assert len(got.peak_index) == 8


def _bev_at(m: AerialMap, xy, yaw, rng):
    """A perfect ground BEV on another "day" (the map in the robot frame, gain, offset, noise), a
    third of the cells missing (that of tests/matching/test_classical.py)."""
    chip = extract_chips(m, np.array([xy]), [yaw], GRID.shape[0], chip_resolution=0.3).images[0]
    colour = 0.8 * chip.transpose(2, 0, 1) / 255.0 + 0.1 + rng.normal(0, 0.03, (3, *GRID.bev_shape))
    weight = (rng.random(GRID.bev_shape) > 0.3).astype(np.float32)
    weight[:, : GRID.shape[1] // 3] = 0
    return colour.astype(np.float32), weight


def assert_same_registration(got, want) -> None:
    assert (got.accepted, got.reason) == (want.accepted, want.reason)
    assert math.hypot(got.x - want.x, got.y - want.y) < 1e-3
    assert abs(got.yaw - want.yaw) < 1e-5
    np.testing.assert_allclose(got.covariance, want.covariance, rtol=1e-3, atol=1e-9)
    assert got.yaw_variance == pytest.approx(want.yaw_variance, rel=1e-3)
    assert got.score == pytest.approx(want.score, abs=1e-5)
    assert got.extras["peak_xyyaw"] == pytest.approx(want.extras["peak_xyyaw"], abs=1e-9)
    a, b = got.diagnostics.scan, want.diagnostics.scan
    np.testing.assert_array_equal(a.yaws, b.yaws)
    np.testing.assert_array_equal(np.isneginf(a.volume), np.isneginf(b.volume))
    finite = np.isfinite(b.volume)
    np.testing.assert_allclose(a.volume[finite], b.volume[finite], rtol=0, atol=1e-5)


@pytest.mark.parametrize(("yaw_deg", "radius", "yaw_range"), [(0.0, None, None), (100.0, 6.0, 10.0), (-135.0, 4.0, 6.0)])
def test_registration_matches_the_classical_matcher(yaw_deg, radius, yaw_range):
    rng = np.random.default_rng(1)
    m = textured_map()
    truth = m.pixel_to_world(np.array([[250.0, 240.0]]))[0] + [1.0, -0.5]
    colour, weight = _bev_at(m, truth, math.radians(yaw_deg), rng)
    cfg = ClassicalConfig(grid=GRID, search_radius_m=8.0)
    prior = truth + [-1.5, 1.2]
    args = (2.0, colour, weight, prior, math.radians(yaw_deg + 3.0), radius, yaw_range)
    want = ClassicalMatcher(m, cfg).scan(*args)
    got = ReferenceMatcher(m, cfg).scan(*args)
    assert want.accepted, want.reason
    assert math.hypot(got.x - truth[0], got.y - truth[1]) < 0.3  # a real registration, within a cell
    assert_same_registration(got, want)


def test_rejections_match():
    m = textured_map()
    xy = m.pixel_to_world(np.array([[250.0, 250.0]]))[0]
    cfg = ClassicalConfig(grid=GRID, search_radius_m=6.0)
    empty = (np.zeros((3, *GRID.bev_shape), np.float32), np.zeros(GRID.bev_shape, np.float32))
    got, want = ReferenceMatcher(m, cfg).scan(0.0, *empty, xy, 0.0), ClassicalMatcher(m, cfg).scan(0.0, *empty, xy, 0.0)
    assert not got.accepted and got.reason == want.reason and "coverage" in got.reason
    plain = AerialMap(image=np.full((300, 300, 3), 120, np.uint8), resolution=0.3, top_left=(0.0, 90.0))
    noise = (np.random.default_rng(0).random((3, *GRID.bev_shape)).astype(np.float32), np.ones(GRID.bev_shape, np.float32))
    centre = plain.pixel_to_world(np.array([[150.0, 150.0]]))[0]
    got, want = ReferenceMatcher(plain, cfg).scan(0.0, *noise, centre, 0.0), ClassicalMatcher(plain, cfg).scan(0.0, *noise, centre, 0.0)
    assert not got.accepted and got.reason == want.reason
    off = Estimate(1.0, m.bounds[0] - 50.0, xy[1], 0.0, np.eye(3))
    assert ReferenceMatcher(m, cfg).register(ReferenceLocalBev(cfg), off).reason == "estimate outside the map"


def test_a_synthetic_drive_registers_alike_without_the_kernels(tiny_world, monkeypatch):
    """Frames of a generated drive through both pipelines with the default settings: the same
    window BEVs and registrations at every frame; the reference runs with every ``_core`` function
    made to raise."""
    from bevloc.io import BagReader
    from bevloc.maps import load_map
    from bevloc.trajectory import read_tum

    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    m, gt = load_map(world / "map.tif"), read_tum(bag.with_suffix(".gt.tum"))
    frames = list(BagReader(bag).frames())
    cfg = ClassicalConfig()
    rust, ref = LocalBev(cfg), ReferenceLocalBev(cfg)
    rust_matcher, ref_matcher = ClassicalMatcher(m, cfg), ReferenceMatcher(m, cfg)
    priors = []
    for f in frames:
        rust.add(f, f.odom)
        k = int(np.argmin(np.abs(gt[:, 0] - f.stamp)))
        priors.append(Estimate(f.stamp, gt[k, 1] + 1.0, gt[k, 2] - 0.7, gt[k, 3] + 0.03, np.diag([0.5, 0.5, 1e-4])))
    want = [rust_matcher.register(rust, priors[-1])]
    rust2 = LocalBev(cfg)
    for f in frames[:-3]:
        rust2.add(f, f.odom)
    want.append(rust_matcher.register(rust2, priors[-4]))

    def no_kernel(*args, **kwargs):
        raise AssertionError("bevloc.reference called a _core kernel")

    for name in dir(_core):
        if isinstance(getattr(_core, name), types.BuiltinFunctionType):
            monkeypatch.setattr(_core, name, no_kernel)
    ref2 = ReferenceLocalBev(cfg)
    for n, f in enumerate(frames):
        ref.add(f, f.odom)
        if n < len(frames) - 3:
            ref2.add(f, f.odom)
    got = [ref_matcher.register(ref, priors[-1]), ref_matcher.register(ref2, priors[-4])]
    monkeypatch.undo()
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.diagnostics.scan.bev[0], w.diagnostics.scan.bev[0], rtol=0, atol=1e-5)
        np.testing.assert_allclose(g.diagnostics.scan.bev[1], w.diagnostics.scan.bev[1], rtol=0, atol=1e-5)
        assert_same_registration(g, w)
    assert any(w.accepted for w in want)
