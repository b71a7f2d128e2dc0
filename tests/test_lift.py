"""The torch lifting / temporal stack (``bevloc.lift``) against the Rust forward, and gradients."""

from __future__ import annotations

import numpy as np
import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module
from geometry_cases import SMALL_GRID, optical_to_flu, random_depth, random_K

from bevloc import GridSpec, _core, lift
from bevloc import errors as E


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def _frame(rng, h=32, w=48, c=4, stride=2, dtype=np.float32):
    depth = random_depth(rng, h, w, hi=5.0)
    K = random_K(rng, w, h)
    T = optical_to_flu(0.6)
    feats = rng.normal(size=(c, h // stride, w // stride)).astype(dtype)
    return feats, depth, K, T


@pytest.mark.parametrize("stride", [1, 2, 4])
@pytest.mark.parametrize("grid", [SMALL_GRID, GridSpec()], ids=["small", "paper"])
def test_lift_to_bev_matches_rust_forward(rng, stride, grid):
    feats, depth, K, T = _frame(rng, stride=stride)
    bev, occ = lift.lift_to_bev(torch.from_numpy(feats), depth, K, T, grid, stride, 0.1, 4.5)
    rbev, rocc = _core.lift_bev(feats, depth, K, T, *grid.core_args(), stride, 0.1, 4.5)
    assert bev.shape == (feats.shape[0], *grid.bev_shape) and bev.dtype == torch.float32
    assert occ.dtype == torch.bool and occ.any()
    np.testing.assert_array_equal(occ.numpy(), rocc)
    np.testing.assert_allclose(bev.numpy(), rbev, rtol=1e-5, atol=1e-6)


def test_full_resolution_float32_keeps_precision(rng):
    """float32 features over a whole 384 x 512 frame: the prefix sums are taken in float64."""
    h, w = 384, 512
    depth = rng.uniform(1.0, 15.0, size=(h, w)).astype(np.float32)
    K = np.array([[400.0, 0, 255.5], [0, 400.0, 191.5], [0, 0, 1]])
    T = optical_to_flu(1.5)
    feats = (rng.random(size=(3, h, w)) * 10).astype(np.float32)  # positive, like ReLU features
    bev, occ = lift.lift_to_bev(torch.from_numpy(feats), depth, K, T, GridSpec())
    rbev, rocc = _core.lift_bev(feats, depth, K, T, *GridSpec().core_args())
    np.testing.assert_array_equal(occ.numpy(), rocc)
    np.testing.assert_allclose(bev.numpy(), rbev, rtol=1e-5, atol=1e-5)


def test_batch_equals_frame_by_frame(rng):
    frames = [_frame(rng) for _ in range(3)]
    feats = torch.from_numpy(np.stack([f[0] for f in frames]))
    depth = np.stack([f[1] for f in frames])
    Ks = np.stack([f[2] for f in frames])
    T = frames[0][3]
    bev, occ = lift.lift_to_bev_batch(feats, depth, Ks, T, SMALL_GRID, 2)
    assert bev.shape == (3, 4, *SMALL_GRID.bev_shape) and occ.shape == (3, *SMALL_GRID.bev_shape)
    for k, (f, d, K, _) in enumerate(frames):
        b1, o1 = lift.lift_to_bev(torch.from_numpy(f), d, K, T, SMALL_GRID, 2)
        torch.testing.assert_close(bev[k], b1)
        assert torch.equal(occ[k], o1)


def test_gradcheck_lift(rng):
    feats, depth, K, T = _frame(rng, h=12, w=16, c=2, stride=2, dtype=np.float64)
    x = torch.from_numpy(feats).requires_grad_()
    assert lift.lift_to_bev(x, depth, K, T, SMALL_GRID, 2)[1].sum() >= 3
    assert torch.autograd.gradcheck(lambda f: lift.lift_to_bev(f, depth, K, T, SMALL_GRID, 2)[0], (x,))


def test_gradient_reaches_exactly_the_lifted_cells(rng):
    feats, depth, K, T = _frame(rng)
    x = torch.from_numpy(feats).requires_grad_()
    bev, occ = lift.lift_to_bev(x, depth, K, T, SMALL_GRID, 2)
    bev.sum().backward()
    pts, valid = _core.unproject(depth, K, 2)
    idx = _core.voxelize(pts.reshape(-1, 3), T, *SMALL_GRID.core_args(), valid.reshape(-1)).reshape(valid.shape)
    grad = x.grad.abs().sum(0).numpy()
    assert (grad[idx < 0] == 0).all()  # invalid depth / outside the grid: no gradient
    assert (grad > 0).sum() > 0 and ((grad > 0) <= (idx >= 0)).all()
    # a voxel holding n cells passes 1/n of its (winning) gradient to each of them
    assert x.grad.abs().max() <= 1.0 + 1e-6


def test_lift_bad_input(rng):
    feats, depth, K, T = _frame(rng)
    with pytest.raises(E.ShapeError, match="features"):
        lift.lift_to_bev(torch.from_numpy(feats[:, :-1]), depth, K, T, SMALL_GRID, 2)
    with pytest.raises(E.ShapeError, match="depth"):
        lift.lift_to_bev(torch.from_numpy(feats), depth[None], K, T, SMALL_GRID, 2)
    with pytest.raises(E.DtypeError, match="depth"):
        lift.lift_to_bev(torch.from_numpy(feats), depth.astype(np.float64), K, T, SMALL_GRID, 2)
    bad = T.copy()
    bad[0, 0] = 2.0
    with pytest.raises(E.InvalidValueError, match="T_grid_cam"):
        lift.lift_to_bev(torch.from_numpy(feats), depth, K, bad, SMALL_GRID, 2)


# --- temporal stack -------------------------------------------------------------------------------


def _poses(rng, b):
    steps = np.column_stack([rng.uniform(0.2, 0.6, b), rng.normal(scale=0.05, size=b), rng.normal(scale=0.15, size=b)])
    return np.cumsum(steps, axis=0) + [100.0, -40.0, 3.0]


@pytest.mark.parametrize("b", [1, 3, 8])
def test_temporal_stack_torch_matches_rust(rng, b):
    bevs = rng.normal(size=(b, 3, *SMALL_GRID.bev_shape)).astype(np.float32)
    poses = _poses(rng, b)
    got = lift.temporal_stack_torch(torch.from_numpy(bevs), torch.from_numpy(poses), SMALL_GRID)
    want = _core.temporal_stack(bevs, poses, SMALL_GRID.voxel_size[:2], SMALL_GRID.origin[:2])
    assert got.shape == want.shape == (b * 3, *SMALL_GRID.bev_shape)
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-4, atol=1e-5)


def test_relative_poses_torch_matches_rust(rng):
    poses = np.column_stack([rng.normal(scale=30, size=20), rng.normal(scale=30, size=20), rng.uniform(-np.pi, np.pi, 20)])
    got = lift.relative_poses_torch(torch.from_numpy(poses)).numpy()
    np.testing.assert_allclose(got, _core.relative_poses(poses), atol=1e-9)


def test_gradcheck_temporal_stack(rng):
    bevs = torch.from_numpy(rng.normal(size=(3, 2, 6, 5))).requires_grad_()
    poses = torch.from_numpy(_poses(rng, 3) * [0.2, 0.2, 1.0]).requires_grad_()
    assert torch.autograd.gradcheck(lambda b, p: lift.temporal_stack_torch(b, p, SMALL_GRID), (bevs, poses))


def test_temporal_stack_torch_bad_input():
    with pytest.raises(E.ShapeError, match="bevs"):
        lift.temporal_stack_torch(torch.zeros(2, 4, 4), torch.zeros(2, 3), SMALL_GRID)
    with pytest.raises(E.ShapeError, match="poses"):
        lift.temporal_stack_torch(torch.zeros(2, 1, 4, 4), torch.zeros(2, 2), SMALL_GRID)


def test_small_geometric_inputs_may_be_tensors_or_lists(rng):
    feats, depth, K, T = _frame(rng)
    want = lift.lift_to_bev(torch.from_numpy(feats), depth, K, T, SMALL_GRID, 2)[0]
    got = lift.lift_to_bev(torch.from_numpy(feats), torch.from_numpy(depth), torch.from_numpy(K).float(), T.tolist(), SMALL_GRID, 2)[0]
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
