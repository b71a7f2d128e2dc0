"""Typed wrappers of the Rust geometry kernels (``bevloc._core``) on a :class:`GridSpec`.

Frames (``rust/src/lib.rs``): the camera optical frame (x right, y down, z forward); the grid
frame = robot body frame ``base`` (FLU); ``T_grid_cam`` maps camera coordinates into the grid
frame. BEVs are ``(C, nx, ny)``, axis 1 along +x (forward), axis 2 along +y (left). SE(2) poses
are ``[x, y, yaw]`` in metres and radians.

Conversions: the small geometric inputs (``K``, ``T_grid_cam``, poses) may be any real array-like
and are converted to float64; images, features, BEVs and indices are never converted — a wrong
dtype raises :class:`bevloc.errors.DtypeError`. Non-contiguous arrays are accepted (copied once).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from . import _core
from .grid import GridSpec

__all__ = [
    "unproject",
    "voxelize",
    "pool_bev",
    "voxel_segments",
    "lift_bev",
    "warp_bev",
    "relative_poses",
    "temporal_stack",
]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Bool = npt.NDArray[np.bool_]

_DEFAULT_GRID = GridSpec()


def _f64(a: npt.ArrayLike) -> F64:
    return np.asarray(a, dtype=np.float64)


def unproject(
    depth: F32, K: npt.ArrayLike, stride: int = 1, min_depth: float = 0.0, max_depth: float = math.inf
) -> tuple[F32, Bool]:
    """Depth (H, W) float32 metres + intrinsics K (3, 3) -> camera-frame points
    (H//stride, W//stride, 3) float32 (NaN where invalid) and the validity mask (H//stride,
    W//stride). Feature cell (u', v') uses pixel (stride*u' + stride//2, stride*v' + stride//2).
    Convert 16UC1 millimetres first: ``depth_mm.astype(np.float32) / 1000`` (0 -> invalid)."""
    return _core.unproject(depth, _f64(K), stride, min_depth, max_depth)


def voxelize(points: F32, T_grid_cam: npt.ArrayLike, grid: GridSpec = _DEFAULT_GRID, valid: Bool | None = None) -> I64:
    """Camera-frame points (N, 3) float32 -> flat voxel index (N,) int64 in ``grid``
    (``(i * ny + j) * nz + k``; -1 = invalid, masked out by ``valid`` or outside)."""
    return _core.voxelize(points, _f64(T_grid_cam), *grid.core_args(), valid=valid)


def pool_bev(features: F32, voxel_idx: I64, grid: GridSpec = _DEFAULT_GRID) -> tuple[F32, Bool]:
    """Point features (N, C) float32 + voxel indices (N,) int64 -> per-voxel mean, max over each
    z pillar: BEV (C, nx, ny) float32 and occupancy (nx, ny) bool (empty pillars: 0, False)."""
    return _core.pool_bev(features, voxel_idx, grid.shape)


def voxel_segments(voxel_idx: I64) -> tuple[I64, I64, I64]:
    """``(order, starts, voxels)``: the entries >= 0 of ``voxel_idx`` stably sorted by voxel id,
    segment boundaries (S + 1,) and each segment's voxel id (S,), for the torch cumsum path."""
    return _core.voxel_segments(voxel_idx)


def lift_bev(
    features: F32,
    depth: F32,
    K: npt.ArrayLike,
    T_grid_cam: npt.ArrayLike,
    grid: GridSpec = _DEFAULT_GRID,
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = math.inf,
) -> tuple[F32, Bool]:
    """Feature map (C, H//stride, W//stride) float32 + depth (H, W) float32 metres -> BEV
    (C, nx, ny) float32 and occupancy (nx, ny) bool; the fused, identical form of
    ``pool_bev(features.reshape(C, -1).T, voxelize(*unproject(depth, K, stride, ...), ...))``."""
    return _core.lift_bev(
        features, depth, _f64(K), _f64(T_grid_cam), *grid.core_args(),
        stride=stride, min_depth=min_depth, max_depth=max_depth,
    )


def warp_bev(bev: F32, T_src_dst: npt.ArrayLike, grid: GridSpec = _DEFAULT_GRID) -> F32:
    """Warp a BEV (C, nx, ny) float32 by ``T_src_dst = [x, y, yaw]`` (the destination frame's
    pose in the source frame) with bilinear sampling and zero padding."""
    return _core.warp_bev(bev, _f64(T_src_dst), grid.voxel_size[:2], grid.origin[:2])


def relative_poses(poses: npt.ArrayLike) -> F64:
    """Odometry poses (B, 3) ``T_odom_base_k`` -> ``inv(T_odom_k) * T_odom_ref`` (B, 3) with
    ref = the last pose; yaw wrapped to (-pi, pi]."""
    return _core.relative_poses(_f64(poses))


def temporal_stack(bevs: F32, poses: npt.ArrayLike, grid: GridSpec = _DEFAULT_GRID, out: F32 | None = None) -> F32:
    """BEVs (B, C, nx, ny) float32 with odometry poses (B, 3) -> each warped into the last
    pose's frame, stacked channel-wise (B*C, nx, ny), frame 0 first (the paper's BEV_G).
    ``out``: a C-contiguous float32 (B*C, nx, ny) array to write into and return (a buffer kept
    between calls: no new allocation); it may not share memory with ``bevs``."""
    return _core.temporal_stack(bevs, _f64(poses), grid.voxel_size[:2], grid.origin[:2], out=out)
