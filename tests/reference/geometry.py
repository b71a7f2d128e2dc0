"""numpy reference of the geometry kernels (``bevloc._core``: unproject ... temporal_stack).

Same signatures, frames and units as the native kernels (see ``geometry-contract`` in
``_core.pyi``): camera optical frame (x right, y down, z forward), grid frame = robot body FLU,
flat voxel index ``(i * ny + j) * nz + k``, ``-1`` = none, BEV ``(C, nx, ny)``. Everything is
computed in float64 and cast to the native output dtype at the end. Only the checks a test needs
to compare error classes are made here (shapes, dtypes, intrinsics, rigidity, index bounds).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bevloc.errors import DtypeError, EmptyInputError, InvalidValueError, OutOfBoundsError, ShapeError

__all__ = [
    "unproject",
    "voxelize",
    "pool_bev",
    "voxel_segments",
    "lift_bev",
    "warp_bev",
    "se2_matrix",
    "relative_poses",
    "temporal_stack",
]


def _check(name: str, a: np.ndarray, dtype: type, ndim: int, text: str) -> None:
    if not isinstance(a, np.ndarray) or a.dtype != np.dtype(dtype):
        got = a.dtype if isinstance(a, np.ndarray) else type(a).__name__
        raise DtypeError(f"{name}: expected dtype {np.dtype(dtype)}, got {got}")
    if a.ndim != ndim:
        raise ShapeError(f"{name}: expected shape {text}, got {a.shape}")


def _check_K(K: np.ndarray) -> None:
    _check("K", K, np.float64, 2, "(3, 3)")
    if K.shape != (3, 3):
        raise ShapeError(f"K: expected shape (3, 3), got {K.shape}")
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or any(K[2] != (0, 0, 1)):
        raise InvalidValueError(f"K: expected finite intrinsics with fx, fy > 0 and last row [0, 0, 1], got {K.tolist()}")


def _check_rigid(T: np.ndarray) -> None:
    _check("T_grid_cam", T, np.float64, 2, "(4, 4)")
    if T.shape != (4, 4):
        raise ShapeError(f"T_grid_cam: expected shape (4, 4), got {T.shape}")
    R = T[:3, :3]
    if (
        not np.isfinite(T).all()
        or any(T[3] != (0, 0, 0, 1))
        or np.abs(R.T @ R - np.eye(3)).max() >= 1e-4
        or np.linalg.det(R) <= 0
    ):
        raise InvalidValueError(f"T_grid_cam: expected a rigid transform (SE(3)), got {T.tolist()}")


def unproject(
    depth: np.ndarray, K: np.ndarray, stride: int = 1, min_depth: float = 0.0, max_depth: float = np.inf
) -> tuple[np.ndarray, np.ndarray]:
    """Depth image (H, W) float32 metres -> camera-frame points f32 (H//s, W//s, 3) and a validity
    mask (H//s, W//s). Cell (v', u') samples pixel (s*u' + s//2, s*v' + s//2); invalid -> NaN."""
    _check("depth", depth, np.float32, 2, "(H, W)")
    _check_K(K)
    if depth.size == 0:
        raise EmptyInputError("depth: must not be empty")
    if not 1 <= stride <= min(depth.shape):
        raise InvalidValueError(f"stride: must be in [1, min(H, W) = {min(depth.shape)}], got {stride}")
    if not min_depth <= max_depth:
        raise InvalidValueError(f"min_depth: need min_depth <= max_depth, got {min_depth} > {max_depth}")
    off = stride // 2
    h, w = depth.shape[0] // stride, depth.shape[1] // stride
    v = stride * np.arange(h, dtype=np.float64)[:, None] + off
    u = stride * np.arange(w, dtype=np.float64)[None, :] + off
    z = depth[off : off + stride * h : stride, off : off + stride * w : stride].astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > 0) & (z >= min_depth) & (z <= max_depth)
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    with np.errstate(over="ignore", invalid="ignore"):  # tiny fx, fy: rays beyond float32 are inf
        y = (v - cy) / fy
        x = (u - cx - s * y) / fx
        pts = np.stack(np.broadcast_arrays(x * z, y * z, z), axis=-1)
        pts[~valid] = np.nan
        return pts.astype(np.float32), valid


def voxelize(
    points: np.ndarray,
    T_grid_cam: np.ndarray,
    voxel_size: Sequence[float],
    shape: Sequence[int],
    origin: Sequence[float],
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Camera-frame points f32 (N, 3) -> flat voxel index i64 (N,) of ``T_grid_cam @ p``;
    -1 where the point is non-finite, not ``valid`` or outside the grid."""
    _check("points", points, np.float32, 2, "(N, 3)")
    if points.shape[1] != 3:
        raise ShapeError(f"points: expected shape (N, 3), got {points.shape}")
    _check_rigid(T_grid_cam)
    with np.errstate(over="ignore", invalid="ignore"):  # inf / huge points are binned as -1
        p = points.astype(np.float64) @ T_grid_cam[:3, :3].T + T_grid_cam[:3, 3]
        f = np.floor((p - np.asarray(origin, np.float64)) / np.asarray(voxel_size, np.float64))
    n = np.asarray(shape, np.int64)
    ok = np.isfinite(f).all(axis=1)
    if valid is not None:
        _check("valid", valid, np.bool_, 1, "(N,)")
        if valid.shape[0] != points.shape[0]:
            raise ShapeError(f"valid: expected shape ({points.shape[0]},), got {valid.shape}")
        ok &= valid
    ijk = np.clip(np.where(ok[:, None], f, -1), -1, n).astype(np.int64)
    ok &= ((ijk >= 0) & (ijk < n)).all(axis=1)
    flat = (ijk[:, 0] * n[1] + ijk[:, 1]) * n[2] + ijk[:, 2]
    return np.where(ok, flat, -1).astype(np.int64)


def voxel_segments(voxel_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entries >= 0 grouped by voxel: ``order`` (M,) stable-sorted by voxel id, ``starts`` (S+1,)
    segment boundaries into ``order``, ``voxels`` (S,) ascending voxel id of each segment."""
    _check("voxel_idx", voxel_idx, np.int64, 1, "(N,)")
    keep = np.flatnonzero(voxel_idx >= 0)
    order = keep[np.argsort(voxel_idx[keep], kind="stable")]
    sorted_ids = voxel_idx[order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = sorted_ids[1:] != sorted_ids[:-1]
    first = np.flatnonzero(new)
    starts = np.append(first, len(order)).astype(np.int64)
    return order.astype(np.int64), starts, sorted_ids[first].astype(np.int64)


def pool_bev(features: np.ndarray, voxel_idx: np.ndarray, shape: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Features f32 (N, C) at voxels i64 (N,) -> per-voxel mean, then max over each occupied z
    pillar: BEV f32 (C, nx, ny) (0 where empty) and occupancy bool (nx, ny)."""
    _check("features", features, np.float32, 2, "(N, C)")
    _check("voxel_idx", voxel_idx, np.int64, 1, "(N,)")
    if voxel_idx.shape[0] != features.shape[0]:
        raise ShapeError(f"voxel_idx: expected shape ({features.shape[0]},), got {voxel_idx.shape}")
    nx, ny, nz = (int(s) for s in shape)
    if voxel_idx.size and (voxel_idx.max() >= nx * ny * nz or voxel_idx.min() < -1):
        raise OutOfBoundsError(f"voxel_idx: expected -1 or a flat index in [0, {nx * ny * nz})")
    c = features.shape[1]
    order, starts, voxels = voxel_segments(voxel_idx)
    occupancy = np.zeros(nx * ny, dtype=bool)
    bev = np.zeros((nx * ny, c), dtype=np.float64)
    if len(voxels):
        sums = np.add.reduceat(features[order].astype(np.float64), starts[:-1], axis=0)
        means = sums / np.diff(starts)[:, None]
        pillar = voxels // nz
        bev[:] = -np.inf
        np.maximum.at(bev, pillar, means)
        occupancy[pillar] = True
        bev[~occupancy] = 0.0
    return bev.T.reshape(c, nx, ny).astype(np.float32), occupancy.reshape(nx, ny)


def lift_bev(
    features: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_grid_cam: np.ndarray,
    voxel_size: Sequence[float],
    shape: Sequence[int],
    origin: Sequence[float],
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """features f32 (C, H//s, W//s) + depth f32 (H, W) -> (BEV f32 (C, nx, ny), occupancy)."""
    _check("features", features, np.float32, 3, "(C, H', W')")
    pts, valid = unproject(depth, K, stride, min_depth, max_depth)
    if features.shape[1:] != valid.shape:
        raise ShapeError(f"features: expected shape (C, {valid.shape[0]}, {valid.shape[1]}), got {features.shape}")
    idx = voxelize(pts.reshape(-1, 3), T_grid_cam, voxel_size, shape, origin, valid.reshape(-1))
    return pool_bev(np.ascontiguousarray(features.reshape(features.shape[0], -1).T), idx, shape)


def warp_bev(
    bev: np.ndarray, T_src_dst: np.ndarray, voxel_xy: Sequence[float], origin_xy: Sequence[float]
) -> np.ndarray:
    """Resample BEV f32 (C, X, Y) into the frame whose pose in the source frame is
    ``T_src_dst = [x, y, yaw]``: bilinear, zero outside."""
    _check("bev", bev, np.float32, 3, "(C, X, Y)")
    c, nx, ny = bev.shape
    vx, vy = (float(v) for v in voxel_xy)
    x0, y0 = (float(o) for o in origin_xy)
    T_src_dst = np.asarray(T_src_dst, dtype=np.float64)
    if T_src_dst.shape != (3,):
        raise ShapeError(f"T_src_dst: expected shape (3,), got {T_src_dst.shape}")
    if not np.isfinite(T_src_dst).all():
        raise InvalidValueError(f"T_src_dst: expected finite [x, y, yaw], got {T_src_dst.tolist()}")
    tx, ty, yaw = (float(t) for t in T_src_dst)
    px = (x0 + (np.arange(nx) + 0.5) * vx)[:, None]
    py = (y0 + (np.arange(ny) + 0.5) * vy)[None, :]
    sx = np.cos(yaw) * px - np.sin(yaw) * py + tx
    sy = np.sin(yaw) * px + np.cos(yaw) * py + ty
    fi = (sx - x0) / vx - 0.5
    fj = (sy - y0) / vy - 0.5
    i0, j0 = np.floor(fi).astype(np.int64), np.floor(fj).astype(np.int64)
    wi, wj = fi - i0, fj - j0
    src = bev.astype(np.float64)
    out = np.zeros((c, nx, ny), dtype=np.float64)
    for di, dj, w in ((0, 0, (1 - wi) * (1 - wj)), (1, 0, wi * (1 - wj)), (0, 1, (1 - wi) * wj), (1, 1, wi * wj)):
        ii, jj = i0 + di, j0 + dj
        inside = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        out += np.where(inside, w, 0.0) * src[:, np.clip(ii, 0, nx - 1), np.clip(jj, 0, ny - 1)]
    return out.astype(np.float32)


def se2_matrix(pose: Sequence[float]) -> np.ndarray:
    """[x, y, yaw] -> the 3x3 homogeneous matrix [[R, t], [0, 1]]."""
    x, y, yaw = (float(p) for p in pose)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def relative_poses(poses: np.ndarray) -> np.ndarray:
    """poses f64 (B, 3), poses[k] = T_odom_base_k -> T_k_ref = inv(T_odom_k) @ T_odom_ref with
    ref = the last pose, as [x, y, yaw] with yaw in (-pi, pi]."""
    _check("poses", poses, np.float64, 2, "(B, 3)")
    if poses.shape[1] != 3:
        raise ShapeError(f"poses: expected shape (B, 3), got {poses.shape}")
    if not np.isfinite(poses).all():
        raise InvalidValueError("poses: expected finite [x, y, yaw] rows")
    T_ref = se2_matrix(poses[-1]) if len(poses) else np.eye(3)
    out = np.zeros(poses.shape, dtype=np.float64)
    for k, pose in enumerate(poses):
        T = np.linalg.inv(se2_matrix(pose)) @ T_ref
        yaw = np.arctan2(T[1, 0], T[0, 0])
        out[k] = T[0, 2], T[1, 2], np.pi if yaw == -np.pi else yaw
    return out


def temporal_stack(
    bevs: np.ndarray, poses: np.ndarray, voxel_xy: Sequence[float], origin_xy: Sequence[float]
) -> np.ndarray:
    """B BEVs f32 (B, C, X, Y) with odometry poses (B, 3) -> each warped into the last frame,
    concatenated channel-wise in frame order: f32 (B*C, X, Y) (the paper's BEV_G)."""
    _check("bevs", bevs, np.float32, 4, "(B, C, X, Y)")
    if bevs.shape[0] == 0:
        raise EmptyInputError("bevs: must not be empty")
    if poses.shape[:1] != bevs.shape[:1]:
        raise ShapeError(f"poses: expected shape ({bevs.shape[0]}, 3), got {poses.shape}")
    rel = relative_poses(poses)
    b, c, nx, ny = bevs.shape
    warped = [warp_bev(bevs[k], rel[k], voxel_xy, origin_xy) for k in range(b)]
    return np.concatenate(warped, axis=0) if b else np.zeros((0, nx, ny), np.float32)
