"""The coloured BEV of the classical mode in numpy and OpenCV: one frame lifted, a window warped.

Lifting (``lift_colour_bev``) follows ``rust/src/geometry`` step by step: feature cell
``(v', u')`` samples pixel ``(s u' + s//2, s v' + s//2)`` of an image strided by ``s``; a depth
``z`` in ``[min_depth, max_depth]`` (finite, > 0) gives the optical-frame point
``z ((u - cx - skew y_n) / fx, y_n, 1)``, ``y_n = (v - cy) / fy``, stored as float32 like the
kernel's; ``T_base_cam`` maps it into the grid (body FLU) frame in float64, and
``floor((p - origin) / voxel)`` is its voxel when inside the grid. Each voxel takes the mean colour
of its points, each ``z`` pillar the channel-wise max over its occupied voxels (the paper's
pooling), so the 4th channel is 1 exactly where the pillar has data and 0 elsewhere.

The window (``ReferenceLocalBev``) keeps the last ``window_frames`` BEVs with their odometry poses
``T_odom_base``; ``render`` warps each into the newest body frame with ``T_k_ref = inv(T_odom_k)
T_odom_ref`` (bilinear, zero outside, one ``cv2.warpAffine`` of the 4 channels) and divides the
summed colours by the summed 4th channel: the occupancy-weighted mean colour of the window.

BEVs here are channel-last ``(X, Y, 4)`` float32 (r, g, b in [0, 1], occupancy); ``render``
returns the package's ``(3, X, Y)`` colour and ``(X, Y)`` weight, as ``LocalBev.render`` does.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from ..grid import GridSpec
from ..matching.classical import ClassicalConfig
from ..types import wrap_angle

__all__ = ["ReferenceLocalBev", "lift_colour_bev", "relative_poses", "warp_bev"]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


def lift_colour_bev(
    rgb: npt.NDArray[np.uint8],
    depth: F32,
    K: npt.ArrayLike,
    T_base_cam: npt.ArrayLike,
    grid: GridSpec,
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = math.inf,
) -> F32:
    """One RGB-D frame -> its coloured BEV ``(X, Y, 4)`` float32: channels 0-2 are, per channel,
    the max over the pillar's occupied voxels of the voxel's mean colour (in [0, 1]); channel 3 is
    1 where the pillar holds a point, else 0 (with zero colour).

    Args:
        rgb: ``(H, W, 3)`` uint8, registered to ``depth``.
        depth: ``(H, W)`` float32 metres along the optical axis (NaN / 0 / inf = no return).
        K: ``(3, 3)`` intrinsics (pixel centres at integers); ``T_base_cam``: ``(4, 4)``.
        grid: the lifting grid in the body frame; ``stride``: sample every ``stride``-th pixel.
    """
    K, T = np.asarray(K, np.float64), np.asarray(T_base_cam, np.float64)
    s, off = int(stride), int(stride) // 2
    h, w = depth.shape[0] // s, depth.shape[1] // s
    z32 = depth[off : off + s * h : s, off : off + s * w : s]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z32) & (z32 > 0) & (z32 >= np.float32(min_depth)) & (z32 <= np.float32(max_depth))
    cells = np.flatnonzero(valid)  # row-major cell order, as the kernel visits them
    rows, cols = np.divmod(cells, w)
    pixels = (s * rows + off) * depth.shape[1] + (s * cols + off)  # flat index into the full image
    z = depth.reshape(-1)[pixels].astype(np.float64)
    # rays per feature row / column, then the optical-frame point rounded to float32 (the kernel's)
    yn = ((s * np.arange(h, dtype=np.float64) + off - K[1, 2]) / K[1, 1])[rows]
    u = (s * np.arange(w, dtype=np.float64) + off - K[0, 2])[cols]
    p_cam = [((u - K[0, 1] * yn) / K[0, 0] * z), yn * z, z]
    x_c, y_c, z_c = (v.astype(np.float32).astype(np.float64) for v in p_cam)
    voxel, (nx, ny, nz), origin = grid.core_args()
    flat = np.zeros(len(z), np.int64)
    inside = np.ones(len(z), bool)
    for a, n in enumerate((nx, ny, nz)):
        R, t = T[a, :3], T[a, 3]
        p = R[0] * x_c + R[1] * y_c + R[2] * z_c + t  # elementwise, the kernel's order of operations
        f = (p - origin[a]) / voxel[a]
        inside &= (f >= 0) & (f < n)
        flat = flat * n + np.where(inside, f, 0).astype(np.int64)
    flat = flat[inside]
    colour = rgb.reshape(-1, 3)[pixels[inside]].astype(np.float32) / 255.0
    # per-voxel mean, then the max over each pillar's voxels; colours are >= 0, so the 0 of an
    # empty voxel never wins over an occupied one and an empty pillar stays 0
    n_vox = nx * ny * nz
    counts = np.bincount(flat, minlength=n_vox)
    sums = np.stack([np.bincount(flat, weights=colour[:, ch], minlength=n_vox) for ch in range(3)])
    means = (sums / np.maximum(counts, 1)).astype(np.float32).reshape(3, nx * ny, nz)  # (3, pillar, k)
    pillar = means[:, :, 0].copy()
    for k in range(1, nz):  # a short loop: much faster than a reduce over the middle axis
        np.maximum(pillar, means[:, :, k], out=pillar)
    bev = np.empty((nx * ny, 4), np.float32)
    bev[:, :3] = pillar.T
    bev[:, 3] = (counts.reshape(nx * ny, nz) > 0).any(axis=1)
    return bev.reshape(nx, ny, 4)


def relative_poses(poses: npt.ArrayLike) -> F64:
    """Odometry poses ``(B, 3)`` ``T_odom_base_k`` -> ``T_k_ref = inv(T_odom_k) T_odom_ref``
    ``(B, 3)`` with ref = the last pose (each frame's pose seen from the newest), yaw wrapped."""
    p = np.asarray(poses, np.float64).reshape(-1, 3)
    ref = p[-1]
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    dx, dy = ref[0] - p[:, 0], ref[1] - p[:, 1]
    yaw = np.asarray(wrap_angle(ref[2] - p[:, 2]), np.float64).reshape(-1)
    return np.stack([c * dx + s * dy, -s * dx + c * dy, yaw], axis=1)


def warp_bev(bev: F32, T_src_dst: npt.ArrayLike, grid: GridSpec) -> F32:
    """Resample a channel-last BEV ``(X, Y, C)`` (C <= 4) into the frame whose pose in the BEV's
    frame is ``T_src_dst = [x, y, yaw]``: output cell ``(i, j)`` reads the source at the point
    ``T_src_dst`` applied to its centre; bilinear, zero outside."""
    tx, ty, yaw = (float(v) for v in np.asarray(T_src_dst, np.float64))
    (vx, vy, _), _, (x0, y0, _) = grid.core_args()
    c, s = math.cos(yaw), math.sin(yaw)
    # source continuous index (fi, fj) of output (i, j): affine in (i, j); OpenCV's x is j, y is i
    fi0 = (tx + c * (x0 + 0.5 * vx) - s * (y0 + 0.5 * vy) - x0) / vx - 0.5
    fj0 = (ty + s * (x0 + 0.5 * vx) + c * (y0 + 0.5 * vy) - y0) / vy - 0.5
    M = np.array([[c, s * vx / vy, fj0], [-s * vy / vx, c, fi0]])
    nx, ny = bev.shape[:2]
    out = cv2.warpAffine(bev, M, (ny, nx), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return np.asarray(out, np.float32).reshape(bev.shape)


class ReferenceLocalBev:
    """The coloured BEV of the last ``cfg.window_frames`` frames, warped into the newest body
    frame: ``bevloc.matching.classical.LocalBev`` in numpy and OpenCV (same interface)."""

    def __init__(self, cfg: ClassicalConfig, min_frames: int = 1) -> None:
        self.cfg = cfg
        self.min_frames = int(min_frames)  #: frames needed before ``ready()``
        self._frames: deque[tuple[F32, F64]] = deque(maxlen=cfg.window_frames)

    def add(self, frame: Any, odom: npt.ArrayLike) -> None:
        """Add a ``bevloc.io.Frame`` at odometry pose ``odom`` = ``T_odom_base`` ``[x, y, yaw]``."""
        self.add_images(frame.rgb, frame.depth, frame.K, frame.T_base_cam, odom)

    def add_images(self, rgb: npt.NDArray[np.uint8], depth: F32, K: npt.ArrayLike, T_base_cam: npt.ArrayLike,
                   odom: npt.ArrayLike) -> None:
        """rgb ``(H, W, 3)`` uint8, depth ``(H, W)`` float32 m, K ``(3, 3)``, T_base_cam ``(4, 4)``,
        odom ``(3,)``: lifted with the configured grid, stride and depth range."""
        c = self.cfg
        bev = lift_colour_bev(rgb, depth, K, T_base_cam, c.grid, c.stride, c.min_depth, c.max_depth)
        self._frames.append((bev, np.asarray(odom, np.float64).reshape(3)))

    def ready(self) -> bool:
        """Whether at least ``min_frames`` frames are in the window."""
        return len(self._frames) >= self.min_frames

    def __len__(self) -> int:
        return len(self._frames)

    def bevs(self) -> list[F32]:
        """The window's BEVs ``(X, Y, 4)``, oldest first, each in its own body frame."""
        return [b for b, _ in self._frames]

    def render(self) -> tuple[F32, F32]:
        """(colour ``(3, X, Y)`` float32 in [0, 1], weight ``(X, Y)`` float32 in [0, 1]) in the
        newest frame's body frame."""
        rel = relative_poses(np.stack([p for _, p in self._frames]))
        stack = np.stack([warp_bev(b, r, self.cfg.grid) for (b, _), r in zip(self._frames, rel)])
        wsum = stack[..., 3].sum(axis=0)
        colour = stack[..., :3].sum(axis=0) / np.maximum(wsum, np.float32(1e-6))[..., None]
        return np.ascontiguousarray(colour.transpose(2, 0, 1), np.float32), np.clip(wsum, 0.0, 1.0).astype(np.float32)
