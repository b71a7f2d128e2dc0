"""Differentiable lifting of image features to a bird's-eye view, and temporal BEV stacking (torch).

This is the training path of the Rust forward kernels ``bevloc.geometry.lift_bev`` and
``bevloc.geometry.temporal_stack``, and gives the same numbers (tests check it). The discrete part —
which voxel each feature cell falls into — does not need gradients and is computed by the Rust
kernels (``bevloc.geometry.unproject``, ``voxelize``, ``voxel_segments``); the feature arithmetic is done in torch
so gradients flow to the features (and, for the temporal stack, to the BEVs and the poses):

1. per-voxel mean with the cumsum trick (Lift-Splat-Shoot, as the paper does): features sorted by
   voxel, prefix-summed, and each voxel's sum read as the difference of two prefix sums;
2. max over the occupied voxels of each z pillar; an empty pillar gives 0.

Frames: camera optical (x right, y down, z forward) -> grid frame = robot body FLU through
``T_grid_cam``; BEV ``(C, nx, ny)`` with nx along +x (forward) and ny along +y (left). Depth is in
metres (16-bit millimetre images: ``depth_mm.astype(np.float32) / 1000`` first) and must be
float32 (never converted); ``K`` and ``T_grid_cam`` may be any real array-like (cast to float64).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from . import geometry
from .errors import ShapeError
from .grid import GridSpec

__all__ = ["lift_to_bev", "lift_to_bev_batch", "relative_poses_torch", "warp_bev_torch", "temporal_stack_torch"]

ArrayLike = np.ndarray | torch.Tensor


def _np(x: ArrayLike) -> np.ndarray:
    """A numpy view of a tensor (detached, on the CPU) or the array itself; dtype unchanged."""
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def _voxel_indices(
    depth: ArrayLike, K: ArrayLike, T_grid_cam: ArrayLike, grid: GridSpec, stride: int, min_depth: float, max_depth: float
) -> tuple[np.ndarray, tuple[int, int]]:
    """Flat voxel index i64 (H//s * W//s,) of every feature cell (row-major), -1 = none."""
    points, valid = geometry.unproject(_np(depth), _np(K), stride, min_depth, max_depth)
    idx = geometry.voxelize(points.reshape(-1, 3), _np(T_grid_cam), grid, valid.reshape(-1))
    return idx, valid.shape


def _pool(cells: torch.Tensor, voxel_idx: np.ndarray, num_pillars: int, nz: int) -> tuple[torch.Tensor, torch.Tensor]:
    """cells (C, N) at flat voxel ids (N,) -> pillar maxima of voxel means (C, P), occupancy (P,).

    Channel-major throughout, so the gather, the prefix sum and the scatter run along the
    contiguous last axis."""
    order, starts, voxels = (torch.from_numpy(a).to(cells.device) for a in geometry.voxel_segments(voxel_idx))
    c = cells.shape[0]
    # Prefix sums in float64: a float32 cumsum over 1e5 cells loses the digits that the difference
    # of two large prefix sums needs (the segment sums would be off by ~1e-2 for unit features).
    wide = torch.float64 if cells.dtype in (torch.float16, torch.bfloat16, torch.float32) else cells.dtype
    prefix = F.pad(torch.cumsum(cells.index_select(1, order).to(wide), dim=1), (1, 0))
    sums = prefix.index_select(1, starts[1:]) - prefix.index_select(1, starts[:-1])
    means = (sums / (starts[1:] - starts[:-1]).to(wide)).to(cells.dtype)
    pillar = voxels // nz
    bev = cells.new_zeros(c, num_pillars).scatter_reduce(
        1, pillar[None].expand(c, -1), means, reduce="amax", include_self=False
    )
    occupancy = torch.zeros(num_pillars, dtype=torch.bool, device=cells.device)
    occupancy[pillar] = True
    return bev, occupancy


def lift_to_bev_batch(
    features: torch.Tensor,
    depth: ArrayLike,
    K: ArrayLike,
    T_grid_cam: ArrayLike,
    grid: GridSpec,
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = math.inf,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Lift B frames at once (one cumsum over all of them).

    Args:
        features: (B, C, H//s, W//s) float tensor, feature cell (v', u') at pixel
            (s*u' + s//2, s*v' + s//2); gradients flow back to it.
        depth: (B, H, W) float32 metres (array or tensor); NaN, inf, <= 0 or outside
            [min_depth, max_depth] is invalid and lands nowhere.
        K: (3, 3) or (B, 3, 3) intrinsics of the depth image's pixel grid.
        T_grid_cam: (4, 4) or (B, 4, 4) rigid transforms camera optical -> grid (FLU).
        grid: the voxel grid; stride: feature stride s; min_depth, max_depth: metres.
    Returns:
        bev (B, C, nx, ny) of ``features.dtype`` and occupancy (B, nx, ny) bool.
    """
    if features.ndim != 4:
        raise ShapeError(f"features: expected shape (B, C, H', W'), got {tuple(features.shape)}")
    b, c = features.shape[:2]
    depth_np, K_np, T_np = _np(depth), _np(K), _np(T_grid_cam)
    if depth_np.ndim != 3 or depth_np.shape[0] != b:
        raise ShapeError(f"depth: expected shape ({b}, H, W), got {depth_np.shape}")
    nx, ny, nz = grid.shape
    parts = []
    for k in range(b):
        Kk = K_np if K_np.ndim != 3 else K_np[k]
        Tk = T_np if T_np.ndim != 3 else T_np[k]
        idx, cells = _voxel_indices(depth_np[k], Kk, Tk, grid, stride, min_depth, max_depth)
        if tuple(features.shape[2:]) != cells:
            raise ShapeError(f"features: expected shape ({b}, {c}, {cells[0]}, {cells[1]}), got {tuple(features.shape)}")
        parts.append(np.where(idx >= 0, idx + k * grid.num_voxels, -1))
    flat = features.transpose(0, 1).reshape(c, -1)  # (C, B * cells), a view when B == 1
    bev, occ = _pool(flat, np.concatenate(parts), b * nx * ny, nz)
    return bev.reshape(c, b, nx, ny).transpose(0, 1).contiguous(), occ.reshape(b, nx, ny)


def lift_to_bev(
    features: torch.Tensor,
    depth: ArrayLike,
    K: ArrayLike,
    T_grid_cam: ArrayLike,
    grid: GridSpec,
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = math.inf,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One frame: features (C, H//s, W//s), depth (H, W) float32 m, K (3, 3), T_grid_cam (4, 4)
    -> (bev (C, nx, ny), occupancy (nx, ny) bool). Same values as ``bevloc.geometry.lift_bev``;
    see :func:`lift_to_bev_batch` for the arguments."""
    if features.ndim != 3:
        raise ShapeError(f"features: expected shape (C, H', W'), got {tuple(features.shape)}")
    depth_np = _np(depth)
    if depth_np.ndim != 2:
        raise ShapeError(f"depth: expected shape (H, W), got {depth_np.shape}")
    bev, occ = lift_to_bev_batch(features[None], depth_np[None], K, T_grid_cam, grid, stride, min_depth, max_depth)
    return bev[0], occ[0]


def relative_poses_torch(poses: torch.Tensor) -> torch.Tensor:
    """poses (B, 3) = T_odom_base_k as [x, y, yaw] -> T_k_ref = inv(T_odom_k) T_odom_ref (B, 3),
    ref = the last pose, yaw wrapped to (-pi, pi]; differentiable."""
    if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] == 0:
        raise ShapeError(f"poses: expected shape (B, 3) with B >= 1, got {tuple(poses.shape)}")
    x, y, yaw = poses.unbind(-1)
    c, s = torch.cos(yaw), torch.sin(yaw)
    dx, dy = x[-1] - x, y[-1] - y
    dyaw = yaw[-1] - yaw
    # R_k^T (t_ref - t_k), R_k^T R_ref
    wrapped = torch.atan2(torch.sin(dyaw), torch.cos(dyaw))
    wrapped = torch.where(wrapped == -math.pi, torch.full_like(wrapped, math.pi), wrapped)
    return torch.stack([c * dx + s * dy, -s * dx + c * dy, wrapped], dim=-1)


def warp_bev_torch(bev: torch.Tensor, T_src_dst: torch.Tensor, voxel_xy: Sequence[float], origin_xy: Sequence[float]) -> torch.Tensor:
    """Resample BEVs (B, C, X, Y) into the frames whose poses in the source frames are
    ``T_src_dst`` (B, 3) = [x, y, yaw]: bilinear, zero padding (= ``bevloc.geometry.warp_bev``)."""
    if bev.ndim != 4 or T_src_dst.shape != (bev.shape[0], 3):
        raise ShapeError(f"T_src_dst: expected shape ({bev.shape[0]}, 3) for bev {tuple(bev.shape)}, got {tuple(T_src_dst.shape)}")
    _, _, nx, ny = bev.shape
    vx, vy = (float(v) for v in voxel_xy)
    x0, y0 = (float(o) for o in origin_xy)
    T = T_src_dst.to(torch.float64)
    px = (x0 + (torch.arange(nx, dtype=torch.float64, device=bev.device) + 0.5) * vx)[None, :, None]
    py = (y0 + (torch.arange(ny, dtype=torch.float64, device=bev.device) + 0.5) * vy)[None, None, :]
    c, s = torch.cos(T[:, 2])[:, None, None], torch.sin(T[:, 2])[:, None, None]
    sx = c * px - s * py + T[:, 0, None, None]
    sy = s * px + c * py + T[:, 1, None, None]
    # grid_sample (align_corners=False) maps g in [-1, 1] to the continuous index ((g+1) size - 1)/2;
    # the last axis is (W, H) = (j, i).
    g = torch.stack([2.0 * (sy - y0) / (vy * ny) - 1.0, 2.0 * (sx - x0) / (vx * nx) - 1.0], dim=-1)
    return F.grid_sample(bev, g.to(bev.dtype), mode="bilinear", padding_mode="zeros", align_corners=False)


def temporal_stack_torch(bevs: torch.Tensor, poses: torch.Tensor, grid: GridSpec) -> torch.Tensor:
    """B BEVs (B, C, X, Y) with odometry poses (B, 3) -> every BEV warped into the last (reference)
    frame and concatenated channel-wise in frame order: (B*C, X, Y), the paper's BEV_G.
    Same values as ``bevloc.geometry.temporal_stack``; differentiable in ``bevs`` and ``poses``."""
    if bevs.ndim != 4:
        raise ShapeError(f"bevs: expected shape (B, C, X, Y), got {tuple(bevs.shape)}")
    b, c, nx, ny = bevs.shape
    warped = warp_bev_torch(bevs, relative_poses_torch(poses), grid.voxel_size[:2], grid.origin[:2])  # type: ignore[index]
    return warped.reshape(b * c, nx, ny)
