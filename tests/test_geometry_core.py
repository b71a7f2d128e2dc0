"""Smoke tests of the native geometry bindings: every contract function exists, takes its
documented arguments, and maps bad input to the typed ``bevloc.errors`` classes. The reference
comparisons live in ``tests/test_geometry.py``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bevloc import _core, errors, geometry
from bevloc.grid import GridSpec

K = np.array([[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]])
# Camera 1 m above the base, looking forward (optical z = base x).
T_BASE_CAM = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]])
GRID = GridSpec()


def _depth(h: int = 48, w: int = 64) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform(0.5, 20.0, (h, w)).astype(np.float32)


def test_contract_functions_exist():
    for name in ["unproject", "voxelize", "pool_bev", "voxel_segments", "lift_bev", "warp_bev", "relative_poses", "temporal_stack"]:
        assert callable(getattr(_core, name)), name


def test_fused_lift_equals_the_composition():
    depth = _depth()
    depth[::7, ::5] = np.nan
    feats = np.random.default_rng(1).standard_normal((8, 12, 16)).astype(np.float32)
    bev, occ = geometry.lift_bev(feats, depth, K, T_BASE_CAM, GRID, stride=4, max_depth=15.0)
    pts, valid = geometry.unproject(depth, K, stride=4, max_depth=15.0)
    idx = geometry.voxelize(pts.reshape(-1, 3), T_BASE_CAM, GRID, valid=valid.reshape(-1))
    bev2, occ2 = geometry.pool_bev(np.ascontiguousarray(feats.reshape(8, -1).T), idx, GRID)
    assert bev.shape == (8, 107, 107) and occ.shape == (107, 107)
    np.testing.assert_array_equal(bev, bev2)
    np.testing.assert_array_equal(occ, occ2)
    assert occ.any() and not occ.all()


def test_non_contiguous_inputs_are_accepted():
    depth = _depth(96, 64)
    p1, v1 = _core.unproject(np.ascontiguousarray(depth[::2]), K)
    p2, v2 = _core.unproject(depth[::2], K)
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(p1[v1], p2[v2])


def test_segments_and_poses_shapes():
    order, starts, voxels = geometry.voxel_segments(np.array([3, -1, 1, 3], dtype=np.int64))
    assert order.tolist() == [2, 0, 3] and starts.tolist() == [0, 1, 3] and voxels.tolist() == [1, 3]
    rel = geometry.relative_poses([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2]])
    np.testing.assert_allclose(rel, [[1.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]], atol=1e-12)


def test_warp_and_stack_shapes():
    bevs = np.random.default_rng(2).standard_normal((3, 4, 107, 107)).astype(np.float32)
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.1, 0.05], [1.0, 0.2, 0.1]])
    out = geometry.temporal_stack(bevs, poses, GRID)
    assert out.shape == (12, 107, 107) and out.dtype == np.float32
    np.testing.assert_array_equal(out[8:], bevs[2])
    np.testing.assert_array_equal(geometry.warp_bev(bevs[0], [0.0, 0.0, 0.0], GRID), bevs[0])


def test_temporal_stack_with_full_and_partial_channel_blocks_matches_the_reference():
    # 21 channels: one full block of 16 shares the taps, then a block of 4, then a single channel.
    from reference import geometry as ref

    bevs = np.random.default_rng(3).standard_normal((3, 21, 30, 20)).astype(np.float32)
    poses = np.array([[0.0, 0.0, 0.0], [0.7, -0.4, 0.3], [1.1, 0.2, -0.2]])
    xy = ((0.3, 0.3), (-4.5, -3.0))
    got = _core.temporal_stack(bevs, poses, *xy)
    np.testing.assert_allclose(got, ref.temporal_stack(bevs, poses, *xy), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: _core.unproject(_depth().astype(np.float64), K), errors.DtypeError, "depth: expected dtype float32"),
        (lambda: _core.unproject(_depth()[None], K), errors.ShapeError, r"depth: expected shape \(H, W\)"),
        (lambda: _core.unproject(np.zeros((0, 4), np.float32), K), errors.EmptyInputError, "depth"),
        (lambda: _core.unproject(_depth(), K[:2]), errors.ShapeError, "K"),
        (lambda: _core.unproject(_depth(), K * np.nan), errors.InvalidValueError, "K: intrinsics must be finite"),
        (lambda: _core.unproject(_depth(), np.diag([0.0, 1.0, 1.0])), errors.InvalidValueError, "K: fx"),
        (lambda: _core.unproject(_depth(), K, stride=0), errors.InvalidValueError, "stride"),
        (lambda: _core.unproject(_depth(), K, min_depth=3.0, max_depth=1.0), errors.InvalidValueError, "min_depth"),
        (lambda: geometry.voxelize(np.zeros((4, 3), np.float32), 2 * np.eye(4)), errors.InvalidValueError, "T_grid_cam"),
        (lambda: geometry.voxelize(np.zeros((4, 3), np.float32), np.diag([1.0, 1.0, -1.0, 1.0])), errors.InvalidValueError, "T_grid_cam: .*det"),
        (lambda: geometry.voxelize(np.zeros((4, 2), np.float32), np.eye(4)), errors.ShapeError, "points"),
        (lambda: geometry.voxelize(np.zeros((4, 3), np.float32), np.eye(4), valid=np.ones(3, bool)), errors.ShapeError, "valid"),
        (lambda: _core.voxelize(np.zeros((4, 3), np.float32), np.eye(4), (0.3, -1.0, 3.0), (1, 1, 1), (0.0, 0.0, 0.0)), errors.InvalidValueError, "voxel_size"),
        (lambda: _core.voxelize(np.zeros((4, 3), np.float32), np.eye(4), (0.3, 0.3, 3.0), (1, 0, 1), (0.0, 0.0, 0.0)), errors.InvalidValueError, "shape"),
        (lambda: _core.voxelize(np.zeros((4, 3), np.float32), np.eye(4), (0.3, 0.3), (1, 1, 1), (0.0, 0.0, 0.0)), errors.ShapeError, "voxel_size"),
        (lambda: _core.pool_bev(np.zeros((2, 3), np.float32), np.array([0, 10**6]), (2, 2, 2)), errors.OutOfBoundsError, "voxel_idx"),
        (lambda: _core.pool_bev(np.zeros((2, 3), np.float32), np.array([0, 1, 2]), (2, 2, 2)), errors.ShapeError, "voxel_idx"),
        (lambda: _core.pool_bev(np.zeros((2, 0), np.float32), np.array([0, 1]), (2, 2, 2)), errors.EmptyInputError, "features"),
        (lambda: _core.pool_bev(np.zeros((2, 3), np.float32), np.array([0, 1], np.int32), (2, 2, 2)), errors.DtypeError, "voxel_idx"),
        (lambda: geometry.lift_bev(np.zeros((4, 5, 5), np.float32), _depth(), K, T_BASE_CAM, stride=4), errors.ShapeError, "features"),
        (lambda: geometry.warp_bev(np.zeros((2, 4, 4), np.float32), [0.0, np.inf, 0.0]), errors.InvalidValueError, "T_src_dst"),
        (lambda: geometry.warp_bev(np.zeros((0, 4, 4), np.float32), [0.0, 0.0, 0.0]), errors.EmptyInputError, "bev"),
        (lambda: geometry.temporal_stack(np.zeros((2, 1, 4, 4), np.float32), np.zeros((3, 3))), errors.ShapeError, "poses"),
        (lambda: geometry.relative_poses(np.zeros((0, 3))), errors.EmptyInputError, "poses"),
        (lambda: _core.warp_bev([[[1.0]]], np.zeros(3), (0.3, 0.3), (0.0, 0.0)), errors.DtypeError, "bev"),
    ],
)
def test_bad_input_raises_typed_errors(call, exc, match):
    with pytest.raises(exc, match=match):
        call()
