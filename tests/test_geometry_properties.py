"""Property tests: random shapes and values at every geometry kernel give either the numpy
reference's result or a documented ``bevloc.errors`` exception — never a crash or a wrong answer."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_cases import assert_idx_match, random_rigid
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bevloc import GridSpec, _core
from bevloc.errors import BevlocError
from reference import geometry as ref

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

any_f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
depth_f32 = st.one_of(st.floats(0.0, 20.0, width=32), st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -1.0]))
small_f = st.floats(-1e3, 1e3, width=32)


def call(fn, *args):
    """The kernel's result, or None when it raised a documented bevloc error."""
    try:
        return fn(*args)
    except BevlocError:
        return None


@st.composite
def grids(draw) -> GridSpec:
    vs = tuple(draw(st.sampled_from([0.25, 0.3, 0.5, 1.0, 1.7])) for _ in range(3))
    shape = tuple(draw(st.integers(1, 6)) for _ in range(3))
    origin = tuple(draw(st.floats(-3, 0)) for _ in range(3))
    return GridSpec(voxel_size=vs, shape=shape, origin=origin)


@st.composite
def intrinsics(draw) -> np.ndarray:
    fx, fy = draw(st.floats(-10, 500)), draw(st.floats(-10, 500))
    K = np.array([[fx, draw(st.floats(-5, 5)), draw(st.floats(-50, 50))], [0.0, fy, draw(st.floats(-50, 50))], [0, 0, 1.0]])
    if draw(st.integers(0, 9)) == 0:
        K[draw(st.integers(0, 2)), draw(st.integers(0, 2))] = draw(st.sampled_from([np.nan, np.inf, 0.0, 2.0]))
    return K


@st.composite
def transforms(draw) -> np.ndarray:
    T = random_rigid(np.random.default_rng(draw(st.integers(0, 2**32 - 1))), scale=2.0)
    kind = draw(st.integers(0, 5))
    if kind == 0:
        T[:3, :3] *= draw(st.floats(0.5, 1.5))
    elif kind == 1:
        T[draw(st.integers(0, 3)), draw(st.integers(0, 3))] += draw(st.sampled_from([1e-6, 1e-3, 0.5, np.nan]))
    return T


@SETTINGS
@given(
    depth=hnp.arrays(np.float32, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=12), elements=depth_f32),
    K=intrinsics(),
    stride=st.integers(0, 5),
    lo=st.floats(0.0, 5.0),
    hi=st.floats(0.0, 25.0),
)
# a subnormal fx: (u - cx - skew y) / fx, never (u - cx) / fx - skew y / fx = inf - inf (found by CI)
@example(depth=np.array([[1.0, 0.0]], np.float32), K=np.array([[2.22507386e-309, 1.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]),
         stride=1, lo=0.0, hi=1.0)
def test_unproject(depth, K, stride, lo, hi):
    got = call(_core.unproject, depth, K, stride, lo, hi)
    if got is None:
        return
    want = ref.unproject(depth, K, stride, lo, hi)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-4)


@SETTINGS
@given(
    points=hnp.arrays(np.float32, st.tuples(st.integers(0, 30), st.just(3)), elements=st.one_of(st.floats(-8, 8, width=32), any_f32)),
    T=transforms(),
    grid=grids(),
    with_mask=st.booleans(),
    seed=st.integers(0, 1000),
)
def test_voxelize(points, T, grid, with_mask, seed):
    valid = np.random.default_rng(seed).random(len(points)) > 0.3 if with_mask else None
    got = call(_core.voxelize, points, T, *grid.core_args(), valid)
    if got is None:
        return
    want = ref.voxelize(points, T, *grid.core_args(), valid)
    with np.errstate(all="ignore"):
        p_grid = points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    assert_idx_match(got, want, p_grid, grid)


@SETTINGS
@given(idx=hnp.arrays(np.int64, st.integers(0, 60), elements=st.integers(-1, 20)))
def test_voxel_segments(idx):
    for g, w in zip(_core.voxel_segments(idx), ref.voxel_segments(idx)):
        np.testing.assert_array_equal(g, w)


@SETTINGS
@given(data=st.data(), grid=grids(), n=st.integers(0, 50), c=st.integers(1, 4))
def test_pool_bev(data, grid, n, c):
    feats = data.draw(hnp.arrays(np.float32, (n, c), elements=small_f))
    idx = data.draw(hnp.arrays(np.int64, (n,), elements=st.integers(-1, grid.num_voxels + 1)))
    got = call(_core.pool_bev, feats, idx, grid.shape)
    if got is None:
        assert n and idx.max() >= grid.num_voxels  # the only documented refusal here
        return
    want = ref.pool_bev(feats, idx, grid.shape)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_allclose(got[0], want[0], rtol=1e-4, atol=1e-3)


@SETTINGS
@given(
    data=st.data(),
    grid=grids(),
    h=st.integers(1, 10),
    w=st.integers(1, 10),
    stride=st.integers(1, 3),
    c=st.integers(1, 3),
    T=transforms(),
)
def test_lift_bev(data, grid, h, w, stride, c, T):
    depth = data.draw(hnp.arrays(np.float32, (h, w), elements=depth_f32))
    fshape = data.draw(st.sampled_from([(c, h // stride, w // stride), (c, h // stride + 1, w // stride)]))
    feats = data.draw(hnp.arrays(np.float32, fshape, elements=small_f))
    K = np.array([[5.0, 0, w / 2], [0, 5.0, h / 2], [0, 0, 1]])
    got = call(_core.lift_bev, feats, depth, K, T, *grid.core_args(), stride)
    if got is None:
        return
    want = ref.lift_bev(feats, depth, K, T, *grid.core_args(), stride)
    # a point within float rounding of a voxel face may fall on either side: compare cell by cell
    both = got[1] & want[1]
    assert (got[1] != want[1]).sum() <= 2
    np.testing.assert_allclose(got[0][:, both], want[0][:, both], rtol=1e-4, atol=1e-3)


@SETTINGS
@given(
    bev=hnp.arrays(np.float32, st.tuples(st.integers(1, 3), st.integers(1, 9), st.integers(1, 9)), elements=small_f),
    pose=hnp.arrays(np.float64, (3,), elements=st.one_of(st.floats(-5, 5), st.sampled_from([np.nan, np.inf]))),
    grid=grids(),
)
def test_warp_bev(bev, pose, grid):
    xy = (grid.voxel_size[:2], grid.origin[:2])
    got = call(_core.warp_bev, bev, pose, *xy)
    if got is None:
        assert not np.isfinite(pose).all()
        return
    np.testing.assert_allclose(got, ref.warp_bev(bev, pose, *xy), rtol=1e-4, atol=2e-3)


@SETTINGS
@given(poses=hnp.arrays(np.float64, st.tuples(st.integers(0, 8), st.just(3)), elements=st.floats(-1e3, 1e3)))
def test_relative_poses(poses):
    got = call(_core.relative_poses, poses)
    if got is None:
        assert len(poses) == 0
        return
    want = ref.relative_poses(poses)
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=1e-7)
    dyaw = np.angle(np.exp(1j * (got[:, 2] - want[:, 2])))  # equal up to the wrap at +-pi
    np.testing.assert_allclose(dyaw, 0.0, atol=1e-9)


@SETTINGS
@given(data=st.data(), b=st.integers(0, 4), grid=grids())
def test_temporal_stack(data, b, grid):
    bevs = data.draw(hnp.arrays(np.float32, (b, 2, grid.shape[0], grid.shape[1]), elements=small_f))
    poses = data.draw(hnp.arrays(np.float64, (b, 3), elements=st.floats(-3, 3)))
    xy = (grid.voxel_size[:2], grid.origin[:2])
    got = call(_core.temporal_stack, bevs, poses, *xy)
    if got is None:
        assert b == 0
        return
    np.testing.assert_allclose(got, ref.temporal_stack(bevs, poses, *xy), rtol=1e-4, atol=2e-3)


@pytest.mark.parametrize("dtype", [np.float16, np.float64, np.int32, np.uint16, object])
def test_every_kernel_refuses_a_wrong_depth_or_feature_dtype(dtype):
    bad = np.ones((4, 4), dtype=dtype)
    with pytest.raises(BevlocError):
        _core.unproject(bad, np.eye(3))
    with pytest.raises(BevlocError):
        _core.pool_bev(bad, np.zeros(4, np.int64), (2, 2, 1))
    with pytest.raises(BevlocError):
        _core.warp_bev(bad[None], np.zeros(3), (1.0, 1.0), (0.0, 0.0))
