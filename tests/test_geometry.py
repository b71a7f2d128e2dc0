"""The native geometry kernels (``bevloc._core``) against the numpy reference, plus bad input."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_cases import (
    SMALL_GRID,
    assert_idx_match,
    optical_to_flu,
    random_depth,
    random_K,
    random_rigid,
)

from bevloc import GridSpec, _core
from bevloc import errors as E
from reference import geometry as ref

GRID_ARGS = SMALL_GRID.core_args()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def assert_points(got, want):
    pts, valid = got
    assert pts.dtype == np.float32 and valid.dtype == np.bool_
    assert pts.shape == want[0].shape and valid.shape == want[1].shape
    np.testing.assert_array_equal(valid, want[1])
    np.testing.assert_allclose(pts, want[0], rtol=1e-5, atol=1e-5)  # NaN == NaN
    assert np.isnan(pts[~valid]).all()


# --- unproject --------------------------------------------------------------------------------


@pytest.mark.parametrize("hw", [(1, 1), (7, 5), (48, 64), (33, 47)])
@pytest.mark.parametrize("stride", [1, 2, 3, 4])
def test_unproject_matches_reference(rng, hw, stride):
    h, w = hw
    depth = random_depth(rng, h, w)
    K = random_K(rng, w, h, skew=stride == 3)
    if stride > min(h, w):  # not even one feature cell
        with pytest.raises(E.InvalidValueError, match=r"stride: must be in \[1, min\(H, W\)"):
            _core.unproject(depth, K, stride)
        return
    assert_points(_core.unproject(depth, K, stride), ref.unproject(depth, K, stride))


def test_unproject_depth_range_is_inclusive(rng):
    depth = np.array([[0.5, 1.0, 2.0, 4.0, 4.0001, 0.4999, 0.0, np.nan, np.inf, -np.inf, -2.0]], np.float32)
    K = np.array([[100.0, 0, 5], [0, 100.0, 0], [0, 0, 1]])
    pts, valid = _core.unproject(depth, K, 1, 0.5, 4.0)
    np.testing.assert_array_equal(valid[0], [1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    assert_points((pts, valid), ref.unproject(depth, K, 1, 0.5, 4.0))
    np.testing.assert_allclose(pts[0, 1], [(1 - 5) / 100.0, 0.0, 1.0], rtol=1e-6)  # pixel centre at u = 1


def test_unproject_stride_samples_the_cell_centre_pixel():
    depth = np.arange(8 * 8, dtype=np.float32).reshape(8, 8) + 1.0
    K = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1]])
    pts, _ = _core.unproject(depth, K, 4)
    assert pts.shape == (2, 2, 3)
    # cell (v'=1, u'=0) -> pixel (u, v) = (2, 6)
    z = depth[6, 2]
    np.testing.assert_allclose(pts[1, 0], [2 * z, 6 * z, z])


def test_unproject_accepts_any_memory_layout(rng):
    big = random_depth(rng, 40, 60)
    K = random_K(rng, 30, 20)
    for depth in (big[::2, ::2], big[::-2, 1::2], np.asfortranarray(big[:20, :30])):
        assert not depth.flags.c_contiguous
        assert_points(_core.unproject(depth, K, 2), ref.unproject(np.ascontiguousarray(depth), K, 2))


def test_unproject_millimetre_depth_after_conversion():
    depth_mm = np.array([[0, 1500, 65535]], np.uint16)
    with pytest.raises(E.DtypeError, match="depth"):
        _core.unproject(depth_mm, np.eye(3))
    pts, valid = _core.unproject(depth_mm.astype(np.float32) / 1000, np.eye(3))
    np.testing.assert_array_equal(valid[0], [False, True, True])
    assert pts[0, 1, 2] == pytest.approx(1.5)


@pytest.mark.parametrize(
    "K, err",
    [
        (np.array([[0.0, 0, 1], [0, 1, 1], [0, 0, 1]]), E.InvalidValueError),  # fx = 0: singular
        (np.array([[1.0, 0, 1], [0, -1, 1], [0, 0, 1]]), E.InvalidValueError),  # fy < 0
        (np.array([[np.nan, 0, 1], [0, 1, 1], [0, 0, 1]]), E.InvalidValueError),
        (np.array([[1.0, 0, 1], [0, 1, 1], [0, 0.1, 1]]), E.InvalidValueError),  # last row
        (np.array([[1.0, 0, 1], [0, 1, 1], [0, 0, 2]]), E.InvalidValueError),
        (np.eye(3)[:2], E.ShapeError),
        (np.eye(4), E.ShapeError),
        (np.eye(3, dtype=np.float32), E.DtypeError),
    ],
)
def test_unproject_rejects_bad_intrinsics(K, err):
    with pytest.raises(err, match="K"):
        _core.unproject(np.ones((4, 4), np.float32), K)


def test_unproject_rejects_bad_depth_and_stride():
    K = np.eye(3)
    with pytest.raises(E.DtypeError, match=r"depth.*float32.*float64"):
        _core.unproject(np.ones((4, 4)), K)
    with pytest.raises(E.ShapeError, match=r"depth: expected shape \(H, W\), got \(4, 4, 1\)"):
        _core.unproject(np.ones((4, 4, 1), np.float32), K)
    with pytest.raises(E.DtypeError, match="depth"):
        _core.unproject([[1.0]], K)
    with pytest.raises(E.InvalidValueError, match="stride"):
        _core.unproject(np.ones((4, 4), np.float32), K, 0)
    with pytest.raises(E.InvalidValueError, match="stride"):
        _core.unproject(np.ones((4, 4), np.float32), K, -2)
    with pytest.raises(E.EmptyInputError, match="depth"):
        _core.unproject(np.ones((0, 4), np.float32), K)
    with pytest.raises(E.InvalidValueError, match="min_depth"):
        _core.unproject(np.ones((4, 4), np.float32), K, 1, 5.0, 1.0)
    with pytest.raises(E.InvalidValueError, match="min_depth"):
        _core.unproject(np.ones((4, 4), np.float32), K, 1, float("nan"))


# --- voxelize ---------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 17, 5000])
def test_voxelize_matches_reference(rng, n):
    T = random_rigid(rng, scale=0.5)
    points = rng.uniform(-4, 4, size=(n, 3)).astype(np.float32)
    points[rng.random(n) < 0.05] = np.nan
    valid = rng.random(n) > 0.1
    for v in (None, valid):
        got = _core.voxelize(points, T, *GRID_ARGS, v)
        want = ref.voxelize(points, T, *GRID_ARGS, v)
        p_grid = points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        assert_idx_match(got, want, p_grid, SMALL_GRID)
        assert (got >= -1).all() and (got < SMALL_GRID.num_voxels).all()


def test_voxelize_boundaries_are_half_open():
    (vx, vy, vz), (nx, ny, nz), (x0, y0, z0) = GRID_ARGS
    points = np.array(
        [
            [x0, y0, z0],  # min corner: voxel (0, 0, 0)
            [x0 + nx * vx, 0, 0],  # max x face: outside
            [x0 + 3 * vx, y0 + 2 * vy, z0 + 1 * vz],  # on a shared face: the upper voxel
            [x0 - 1e-3, 0, 0],  # just below the min x face: outside
            [np.nextafter(np.float32(x0 + nx * vx), np.float32(0)), y0, z0],  # just inside the max face
            [0.0, y0 + ny * vy, 0.0],
            [0.0, 0.0, z0 + nz * vz],
        ],
        np.float32,
    )
    got = _core.voxelize(points, np.eye(4), *GRID_ARGS)
    flat = lambda i, j, k: (i * ny + j) * nz + k  # noqa: E731
    np.testing.assert_array_equal(got, [0, -1, flat(3, 2, 1), -1, flat(nx - 1, 0, 0), -1, -1])
    np.testing.assert_array_equal(got, ref.voxelize(points, np.eye(4), *GRID_ARGS))


def test_invalid_depth_lands_nowhere(rng):
    """The paper's public code put invalid depth (z = 0 -> point at the camera) into the robot's
    voxel; here every invalid pixel gets -1, even with a camera inside the grid."""
    depth = np.array([[0.0, np.nan, np.inf, -1.0, 30.0]], np.float32)
    pts, valid = _core.unproject(depth, np.array([[2.0, 0, 2], [0, 2, 0], [0, 0, 1]]), 1, 0.0, 20.0)
    idx = _core.voxelize(pts.reshape(-1, 3), optical_to_flu(0.5), *GridSpec().core_args(), valid.reshape(-1))
    np.testing.assert_array_equal(idx, -1)
    # also without the mask: the NaN points alone must not be binned
    idx = _core.voxelize(pts.reshape(-1, 3), optical_to_flu(0.5), *GridSpec().core_args())
    assert (idx[:4] == -1).all()


def test_voxelize_accepts_non_contiguous_points(rng):
    big = rng.uniform(-3, 3, size=(200, 6)).astype(np.float32)
    points = big[::2, 1::2]
    assert not points.flags.c_contiguous
    T = random_rigid(rng, 0.3)
    got = _core.voxelize(points, T, *GRID_ARGS)
    want = ref.voxelize(np.ascontiguousarray(points), T, *GRID_ARGS)
    assert_idx_match(got, want, points.astype(np.float64) @ T[:3, :3].T + T[:3, 3], SMALL_GRID)


def test_voxelize_empty_points():
    got = _core.voxelize(np.zeros((0, 3), np.float32), np.eye(4), *GRID_ARGS)
    assert got.shape == (0,) and got.dtype == np.int64


def _bad_T():
    scaled = np.eye(4)
    scaled[:3, :3] *= 1.01
    reflect = np.diag([1.0, 1.0, -1.0, 1.0])
    shear = np.eye(4)
    shear[0, 1] = 0.2
    row = np.eye(4)
    row[3, 0] = 0.5
    nan = np.eye(4)
    nan[0, 3] = np.nan
    return [scaled, reflect, shear, row, nan]


@pytest.mark.parametrize("T", _bad_T(), ids=["scaled", "reflection", "shear", "last-row", "nan"])
def test_voxelize_rejects_non_rigid_transform(T):
    with pytest.raises(E.InvalidValueError, match="T_grid_cam"):
        _core.voxelize(np.zeros((3, 3), np.float32), T, *GRID_ARGS)


def test_voxelize_rejects_bad_arrays():
    pts = np.zeros((5, 3), np.float32)
    with pytest.raises(E.ShapeError, match=r"points.*\(N, 3\).*\(5, 2\)"):
        _core.voxelize(np.zeros((5, 2), np.float32), np.eye(4), *GRID_ARGS)
    with pytest.raises(E.DtypeError, match="points"):
        _core.voxelize(pts.astype(np.float64), np.eye(4), *GRID_ARGS)
    with pytest.raises(E.ShapeError, match="T_grid_cam"):
        _core.voxelize(pts, np.eye(3), *GRID_ARGS)
    with pytest.raises(E.ShapeError, match="valid"):
        _core.voxelize(pts, np.eye(4), *GRID_ARGS, np.ones(4, bool))
    with pytest.raises(E.DtypeError, match="valid"):
        _core.voxelize(pts, np.eye(4), *GRID_ARGS, np.ones(5, np.uint8))


# --- voxel_segments and pool_bev ----------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 10, 3000])
def test_voxel_segments_match_reference(rng, n):
    idx = rng.integers(-1, 40, size=n).astype(np.int64)
    got = _core.voxel_segments(idx)
    for g, w in zip(got, ref.voxel_segments(idx)):
        assert g.dtype == np.int64
        np.testing.assert_array_equal(g, w)
    order, starts, voxels = got
    assert starts[0] == 0 and starts[-1] == (idx >= 0).sum() == len(order)
    for s, v in enumerate(voxels):
        seg = order[starts[s] : starts[s + 1]]
        assert (idx[seg] == v).all() and (np.diff(seg) > 0).all()  # stable


def test_voxel_segments_all_invalid():
    order, starts, voxels = _core.voxel_segments(np.full(7, -1, np.int64))
    assert order.shape == (0,) and voxels.shape == (0,)
    np.testing.assert_array_equal(starts, [0])


@pytest.mark.parametrize("n, c", [(1, 1), (50, 3), (4000, 16)])
def test_pool_bev_matches_reference(rng, n, c):
    shape = SMALL_GRID.shape
    feats = rng.normal(size=(n, c)).astype(np.float32)
    idx = rng.integers(-1, SMALL_GRID.num_voxels, size=n).astype(np.int64)
    bev, occ = _core.pool_bev(feats, idx, shape)
    want_bev, want_occ = ref.pool_bev(feats, idx, shape)
    assert bev.shape == (c, shape[0], shape[1]) and bev.dtype == np.float32
    np.testing.assert_array_equal(occ, want_occ)
    np.testing.assert_allclose(bev, want_bev, rtol=1e-5, atol=1e-5)


def test_pool_bev_on_a_grid_much_larger_than_the_point_set(rng):
    """> 2^20 voxels and few points: the kernel's sparse (sorted) voxel lookup."""
    shape = (1100, 1000, 2)
    n = 600
    idx = rng.integers(-1, 1100 * 1000 * 2, size=n).astype(np.int64)
    idx[:50] = idx[50:100]  # shared voxels, so means are over several points
    feats = rng.normal(size=(n, 2)).astype(np.float32)
    bev, occ = _core.pool_bev(feats, idx, shape)
    want_bev, want_occ = ref.pool_bev(feats, idx, shape)
    np.testing.assert_array_equal(occ, want_occ)
    np.testing.assert_allclose(bev, want_bev, rtol=1e-5, atol=1e-6)
    for g, w in zip(_core.voxel_segments(idx), ref.voxel_segments(idx)):
        np.testing.assert_array_equal(g, w)


def test_pool_bev_mean_then_pillar_max():
    nx, ny, nz = 2, 1, 3
    v = lambda i, j, k: (i * ny + j) * nz + k  # noqa: E731
    idx = np.array([v(0, 0, 0), v(0, 0, 0), v(0, 0, 2), v(1, 0, 1), -1], np.int64)
    feats = np.array([[-4.0], [-2.0], [-5.0], [-7.0], [100.0]], np.float32)
    bev, occ = _core.pool_bev(feats, idx, (nx, ny, nz))
    # pillar 0: max(mean(-4, -2), -5) = -3 (negative values survive; empty voxels are not 0s)
    np.testing.assert_allclose(bev[0, :, 0], [-3.0, -7.0])
    np.testing.assert_array_equal(occ[:, 0], [True, True])
    bev, occ = _core.pool_bev(feats, np.full(5, -1, np.int64), (nx, ny, nz))
    assert not occ.any() and (bev == 0).all()


def test_pool_bev_rejects_bad_input():
    feats = np.zeros((4, 2), np.float32)
    with pytest.raises(E.OutOfBoundsError, match="voxel_idx"):
        _core.pool_bev(feats, np.array([0, 1, 2, 24], np.int64), (2, 3, 4))
    with pytest.raises(E.OutOfBoundsError, match="voxel_idx"):
        _core.pool_bev(feats, np.array([0, -2, 1, 1], np.int64), (2, 3, 4))
    with pytest.raises(E.ShapeError, match="voxel_idx"):
        _core.pool_bev(feats, np.zeros(3, np.int64), (2, 3, 4))
    with pytest.raises(E.InvalidValueError, match="shape"):
        _core.pool_bev(feats, np.zeros(4, np.int64), (2, 0, 4))
    with pytest.raises(E.DtypeError, match="voxel_idx"):
        _core.pool_bev(feats, np.zeros(4, np.int32), (2, 3, 4))
    with pytest.raises(E.DtypeError, match="features"):
        _core.pool_bev(feats.astype(np.float64), np.zeros(4, np.int64), (2, 3, 4))
    with pytest.raises(E.ShapeError, match="features"):
        _core.pool_bev(np.zeros(4, np.float32), np.zeros(4, np.int64), (2, 3, 4))


# --- lift_bev (fused) --------------------------------------------------------------------------


@pytest.mark.parametrize("stride", [1, 2, 4])
@pytest.mark.parametrize("grid", [SMALL_GRID, GridSpec.paper_code()], ids=["small", "paper-code"])
def test_lift_bev_equals_composition_and_reference(rng, stride, grid):
    h, w, c = 48, 64, 5
    depth = random_depth(rng, h, w, hi=6.0)
    K = random_K(rng, w, h)
    T = optical_to_flu(0.7) @ random_rigid(rng, 0.1)
    feats = rng.normal(size=(c, h // stride, w // stride)).astype(np.float32)
    args = grid.core_args()
    bev, occ = _core.lift_bev(feats, depth, K, T, *args, stride, 0.3, 5.0)
    pts, valid = _core.unproject(depth, K, stride, 0.3, 5.0)
    idx = _core.voxelize(pts.reshape(-1, 3), T, *args, valid.reshape(-1))
    cbev, cocc = _core.pool_bev(np.ascontiguousarray(feats.reshape(c, -1).T), idx, args[1])
    np.testing.assert_array_equal(occ, cocc)
    np.testing.assert_allclose(bev, cbev, rtol=1e-6, atol=1e-6)
    rbev, rocc = ref.lift_bev(feats, depth, K, T, *args, stride, 0.3, 5.0)
    assert occ.any()
    assert (occ != rocc).sum() <= 1  # at most a face-straddling point
    np.testing.assert_allclose(bev[:, occ & rocc], rbev[:, occ & rocc], rtol=1e-4, atol=1e-4)


def test_lift_bev_non_contiguous_features(rng):
    depth = random_depth(rng, 16, 16, hi=3.0)
    K = random_K(rng, 16, 16)
    T = optical_to_flu(0.5)
    feats = np.transpose(rng.normal(size=(16, 16, 3)).astype(np.float32), (2, 0, 1))
    assert not feats.flags.c_contiguous
    got = _core.lift_bev(feats, depth, K, T, *GRID_ARGS)
    want = _core.lift_bev(np.ascontiguousarray(feats), depth, K, T, *GRID_ARGS)
    np.testing.assert_array_equal(got[0], want[0])


def test_lift_bev_rejects_feature_shape_mismatch(rng):
    depth = np.ones((16, 16), np.float32)
    with pytest.raises(E.ShapeError, match="features"):
        _core.lift_bev(np.zeros((3, 8, 8), np.float32), depth, np.eye(3), np.eye(4), *GRID_ARGS, 1)
    with pytest.raises(E.ShapeError, match="features"):
        _core.lift_bev(np.zeros((8, 8), np.float32), depth, np.eye(3), np.eye(4), *GRID_ARGS, 2)


# --- warp_bev, relative_poses, temporal_stack ---------------------------------------------------

XY = (SMALL_GRID.voxel_size[:2], SMALL_GRID.origin[:2])


@pytest.mark.parametrize("shape", [(1, 1, 1), (3, 12, 10), (2, 31, 17)])
def test_warp_bev_matches_reference(rng, shape):
    bev = rng.normal(size=shape).astype(np.float32)
    for _ in range(5):
        pose = np.array([rng.normal(scale=1.0), rng.normal(scale=1.0), rng.uniform(-np.pi, np.pi)])
        got = _core.warp_bev(bev, pose, *XY)
        assert got.shape == shape and got.dtype == np.float32
        np.testing.assert_allclose(got, ref.warp_bev(bev, pose, *XY), rtol=1e-4, atol=1e-5)


def test_warp_bev_identity_and_exact_shifts(rng):
    bev = rng.normal(size=(2, 12, 10)).astype(np.float32)
    np.testing.assert_allclose(_core.warp_bev(bev, np.zeros(3), *XY), bev, atol=1e-6)
    vx, vy = XY[0]
    # the destination frame 2 voxels ahead (+x) and 1 voxel left (+y) of the source
    out = _core.warp_bev(bev, np.array([2 * vx, vy, 0.0]), *XY)
    np.testing.assert_allclose(out[:, :-2, :-1], bev[:, 2:, 1:], atol=1e-5)
    assert (out[:, -2:, :] == 0).all() and (out[:, :, -1] == 0).all()


def test_warp_bev_quarter_turn_is_an_index_rotation(rng):
    g = GridSpec(voxel_size=(0.5, 0.5, 1.0), shape=(8, 8, 1))  # centred, square
    bev = rng.normal(size=(1, 8, 8)).astype(np.float32)
    out = _core.warp_bev(bev, np.array([0.0, 0.0, np.pi / 2]), g.voxel_size[:2], g.origin[:2])
    # dst point (x, y) is src point (-y, x): out[i, j] = bev[7 - j, i]
    i, j = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    np.testing.assert_allclose(out[0], bev[0, 7 - j, i], atol=1e-5)


def test_warp_bev_equals_torch_grid_sample(rng):
    torch = pytest.importorskip("torch")
    bev = rng.normal(size=(3, 12, 10)).astype(np.float32)
    pose = np.array([0.3, -0.2, 0.4])
    vx, vy = XY[0]
    x0, y0 = XY[1]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    px = x0 + (np.arange(12) + 0.5)[:, None] * vx
    py = y0 + (np.arange(10) + 0.5)[None, :] * vy
    sx, sy = c * px - s * py + pose[0], s * px + c * py + pose[1]
    grid = np.stack([2 * (sy - y0) / (vy * 10) - 1, 2 * (sx - x0) / (vx * 12) - 1], -1)[None]
    want = torch.nn.functional.grid_sample(
        torch.from_numpy(bev)[None], torch.from_numpy(grid).float(), padding_mode="zeros", align_corners=False
    )[0].numpy()
    np.testing.assert_allclose(_core.warp_bev(bev, pose, *XY), want, rtol=1e-4, atol=1e-5)


def test_warp_bev_rejects_bad_input():
    with pytest.raises(E.ShapeError, match="bev"):
        _core.warp_bev(np.zeros((4, 4), np.float32), np.zeros(3), *XY)
    with pytest.raises(E.DtypeError, match="bev"):
        _core.warp_bev(np.zeros((1, 4, 4)), np.zeros(3), *XY)
    with pytest.raises(E.ShapeError, match="T_src_dst"):
        _core.warp_bev(np.zeros((1, 4, 4), np.float32), np.zeros(2), *XY)
    with pytest.raises(E.InvalidValueError, match="T_src_dst"):
        _core.warp_bev(np.zeros((1, 4, 4), np.float32), np.array([0.0, np.nan, 0.0]), *XY)
    with pytest.raises(E.EmptyInputError, match="bev"):
        _core.warp_bev(np.zeros((0, 4, 4), np.float32), np.zeros(3), *XY)
    with pytest.raises(E.InvalidValueError, match="voxel_xy"):
        _core.warp_bev(np.zeros((1, 4, 4), np.float32), np.zeros(3), (0.0, 1.0), (0.0, 0.0))
    with pytest.raises(E.InvalidValueError, match="origin_xy"):
        _core.warp_bev(np.zeros((1, 4, 4), np.float32), np.zeros(3), (1.0, 1.0), (np.inf, 0.0))


def test_relative_poses_match_plain_composition(rng):
    poses = np.column_stack([rng.normal(scale=20, size=50), rng.normal(scale=20, size=50), rng.uniform(-np.pi, np.pi, 50)])
    got = _core.relative_poses(poses)
    np.testing.assert_allclose(got, ref.relative_poses(poses), atol=1e-9)
    np.testing.assert_allclose(got[-1], [0.0, 0.0, 0.0], atol=1e-12)
    assert (got[:, 2] > -np.pi).all() and (got[:, 2] <= np.pi).all()
    # composing back: T_odom_k @ T_k_ref == T_odom_ref
    for k in range(len(poses)):
        np.testing.assert_allclose(ref.se2_matrix(poses[k]) @ ref.se2_matrix(got[k]), ref.se2_matrix(poses[-1]), atol=1e-9)


def test_relative_poses_translation_is_in_the_earlier_frame():
    """Frame k faces +y (yaw = 90 deg) at the origin; the reference is 2 m north of it, turned
    back to east. Seen from frame k, the reference is 2 m straight ahead (+x) and turned by -90 deg
    (the paper's public code mixed up these indices)."""
    got = _core.relative_poses(np.array([[0.0, 0.0, np.pi / 2], [0.0, 2.0, 0.0]]))
    np.testing.assert_allclose(got[0], [2.0, 0.0, -np.pi / 2], atol=1e-12)


def test_relative_poses_rejects_bad_input():
    with pytest.raises(E.EmptyInputError, match="poses"):
        _core.relative_poses(np.zeros((0, 3)))
    with pytest.raises(E.InvalidValueError, match="poses"):
        _core.relative_poses(np.array([[0.0, 0.0, np.nan], [0.0, 0.0, 0.0]]))
    with pytest.raises(E.ShapeError, match="poses"):
        _core.relative_poses(np.zeros((2, 4)))


def test_relative_poses_yaw_wraps_to_plus_pi():
    got = _core.relative_poses(np.array([[0.0, 0.0, -np.pi / 2], [0.0, 0.0, np.pi / 2]]))
    assert got[0, 2] == pytest.approx(np.pi)
    got = _core.relative_poses(np.array([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]]))
    assert got[0, 2] == pytest.approx(2 * np.pi - 6.0)


@pytest.mark.parametrize("b", [1, 2, 8])
def test_temporal_stack_matches_reference(rng, b):
    bevs = rng.normal(size=(b, 3, 12, 10)).astype(np.float32)
    poses = np.cumsum(rng.normal(scale=[0.3, 0.3, 0.2], size=(b, 3)), axis=0)
    got = _core.temporal_stack(bevs, poses, *XY)
    assert got.shape == (b * 3, 12, 10) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref.temporal_stack(bevs, poses, *XY), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got[-3:], bevs[-1], atol=1e-6)  # the reference frame is unchanged
    rel = _core.relative_poses(poses)
    np.testing.assert_allclose(got[:3], _core.warp_bev(bevs[0], rel[0], *XY), atol=1e-6)  # frame 0 first


def test_temporal_stack_into_a_kept_buffer(rng):
    bevs = rng.normal(size=(4, 3, 12, 10)).astype(np.float32)
    poses = np.cumsum(rng.normal(scale=[0.3, 0.3, 0.2], size=(4, 3)), axis=0)
    out = np.full((12, 12, 10), np.nan, np.float32)
    assert _core.temporal_stack(bevs, poses, *XY, out=out) is out
    np.testing.assert_array_equal(out, _core.temporal_stack(bevs, poses, *XY))
    np.testing.assert_allclose(out, ref.temporal_stack(bevs, poses, *XY), rtol=1e-4, atol=1e-5)
    # a non-contiguous input is copied once; the output is still the same buffer
    assert _core.temporal_stack(bevs[:, ::-1].copy()[:, ::-1], poses, *XY, out=out) is out


def test_temporal_stack_rejects_a_bad_out():
    bevs = np.zeros((2, 3, 4, 4), np.float32)
    poses = np.zeros((2, 3))
    with pytest.raises(E.DtypeError, match="out.*float32"):
        _core.temporal_stack(bevs, poses, *XY, out=np.zeros((6, 4, 4)))
    with pytest.raises(E.DtypeError, match="out"):
        _core.temporal_stack(bevs, poses, *XY, out=[0.0] * 96)
    with pytest.raises(E.ShapeError, match=r"out.*\(6, 4, 4\)"):
        _core.temporal_stack(bevs, poses, *XY, out=np.zeros((3, 4, 4), np.float32))
    with pytest.raises(E.InvalidValueError, match="out.*C-contiguous"):
        _core.temporal_stack(bevs, poses, *XY, out=np.zeros((6, 4, 8), np.float32)[:, :, ::2])
    with pytest.raises(E.InvalidValueError, match="out.*share memory"):
        _core.temporal_stack(bevs, poses, *XY, out=bevs.reshape(6, 4, 4))
    frozen = np.zeros((6, 4, 4), np.float32)
    frozen.flags.writeable = False
    with pytest.raises(E.InvalidValueError, match="out.*writeable"):
        _core.temporal_stack(bevs, poses, *XY, out=frozen)


def test_temporal_stack_rejects_bad_input():
    bevs = np.zeros((2, 1, 4, 4), np.float32)
    with pytest.raises(E.ShapeError, match="poses"):
        _core.temporal_stack(bevs, np.zeros((3, 3)), *XY)
    with pytest.raises(E.ShapeError, match="bevs"):
        _core.temporal_stack(bevs[0], np.zeros((2, 3)), *XY)
    with pytest.raises(E.DtypeError, match="poses"):
        _core.temporal_stack(bevs, np.zeros((2, 3), np.float32), *XY)
    with pytest.raises(E.EmptyInputError, match="bevs"):
        _core.temporal_stack(np.zeros((0, 1, 4, 4), np.float32), np.zeros((0, 3)), *XY)


def test_voxelize_rejects_bad_grids():
    pts = np.zeros((2, 3), np.float32)
    with pytest.raises(E.InvalidValueError, match="voxel_size"):
        _core.voxelize(pts, np.eye(4), (0.3, 0.0, 3.0), (4, 4, 4), (0.0, 0.0, 0.0))
    with pytest.raises(E.InvalidValueError, match="shape"):
        _core.voxelize(pts, np.eye(4), (0.3, 0.3, 3.0), (4, 0, 4), (0.0, 0.0, 0.0))
    with pytest.raises(E.InvalidValueError, match="origin"):
        _core.voxelize(pts, np.eye(4), (0.3, 0.3, 3.0), (4, 4, 4), (0.0, np.nan, 0.0))


# --- the GridSpec wrappers (bevloc.geometry) -----------------------------------------------------


def test_wrappers_equal_the_kernels(rng):
    from bevloc import geometry

    depth = random_depth(rng, 24, 32, hi=6.0)
    K, T = random_K(rng, 32, 24), optical_to_flu(0.8)
    feats = rng.normal(size=(3, 12, 16)).astype(np.float32)
    args = SMALL_GRID.core_args()
    pts, valid = geometry.unproject(depth, K, 2)
    idx = geometry.voxelize(pts.reshape(-1, 3), T, SMALL_GRID, valid.reshape(-1))
    np.testing.assert_array_equal(idx, _core.voxelize(pts.reshape(-1, 3), T, *args, valid.reshape(-1)))
    for g, w in zip(geometry.lift_bev(feats, depth, K.tolist(), T, SMALL_GRID, 2), _core.lift_bev(feats, depth, K, T, *args, 2)):
        np.testing.assert_array_equal(g, w)
    bevs = rng.normal(size=(3, 2, *SMALL_GRID.bev_shape)).astype(np.float32)
    poses = [[0.0, 0.0, 0.0], [0.4, 0.1, 0.1], [0.9, 0.1, 0.2]]  # lists are fine for poses
    np.testing.assert_array_equal(geometry.temporal_stack(bevs, poses, SMALL_GRID), _core.temporal_stack(bevs, np.array(poses), *XY))
    np.testing.assert_array_equal(geometry.warp_bev(bevs[0], poses[1], SMALL_GRID), _core.warp_bev(bevs[0], np.array(poses[1]), *XY))
