"""Random inputs shared by the geometry, lift and property tests (not a test module)."""

from __future__ import annotations

import numpy as np

from bevloc import GridSpec

#: a small grid whose voxel edges are exact binary fractions (boundary tests are exact)
SMALL_GRID = GridSpec(voxel_size=(0.5, 0.25, 1.0), shape=(12, 10, 4), origin=(-1.0, -1.25, -1.0))


def optical_to_flu(height: float = 1.0) -> np.ndarray:
    """T_base_cam of a forward-looking camera ``height`` m above the base: optical z -> body x,
    optical x -> body -y, optical y -> body -z."""
    T = np.eye(4)
    T[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    T[2, 3] = height
    return T


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_rigid(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(scale=scale, size=3)
    return T


def random_K(rng: np.random.Generator, w: int, h: int, skew: bool = False) -> np.ndarray:
    f = rng.uniform(0.5, 1.5) * max(w, h)
    return np.array(
        [[f * rng.uniform(0.9, 1.1), rng.uniform(-2, 2) if skew else 0.0, w / 2 + rng.uniform(-3, 3)],
         [0.0, f, h / 2 + rng.uniform(-3, 3)],
         [0.0, 0.0, 1.0]]
    )


def random_depth(rng: np.random.Generator, h: int, w: int, specials: bool = True, hi: float = 8.0) -> np.ndarray:
    """Depth f32 (h, w) in metres in [0.2, hi], with ~10% NaN / inf / 0 / negative pixels."""
    d = rng.uniform(0.2, hi, size=(h, w)).astype(np.float32)
    if specials and d.size:
        bad = rng.random(size=d.shape) < 0.1
        d[bad] = rng.choice(np.array([np.nan, np.inf, -np.inf, 0.0, -1.0], dtype=np.float32), size=int(bad.sum()))
    return d


def assert_idx_match(got: np.ndarray, ref: np.ndarray, p_grid: np.ndarray, grid: GridSpec, tol: float = 1e-4) -> None:
    """Voxel ids agree, except for points within ``tol`` voxels of a voxel face (where float32
    vs float64 arithmetic may round either way)."""
    assert got.dtype == np.int64 and got.shape == ref.shape
    diff = got != ref
    if diff.any():
        f = (p_grid[diff] - np.asarray(grid.origin)) / np.asarray(grid.voxel_size)
        near = np.abs(f - np.round(f)).min(axis=1) < tol
        assert near.all(), f"{(~near).sum()} voxel ids differ away from any voxel face"
