"""Plain numpy references for the renderer (``bevloc._core.Scene``): bilinear terrain height,
analytic camera rays and the depth of a camera looking at a plane.

Frames and conventions as in ``rust/src/lib.rs``: world ENU metres, camera optical frame
(x right, y down, z forward), ``T_world_cam`` maps camera coordinates into the world, pixel
centres at integer ``(u, v)``. Rasters are north-up: sample ``[r, c]`` sits at
``x = (c + 0.5) * res``, ``y = (rows - r - 0.5) * res``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["bilinear_height", "camera_rays", "plane_depth", "look_at"]


def bilinear_height(height: npt.NDArray[np.float32], res: float, xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Bilinear height (m) of the north-up raster ``height`` (H, W) at world points ``xy``
    (N, 2), clamped to the edge samples outside the sample centres. Returns float64 (N,)."""
    rows, cols = height.shape
    h = height[::-1].astype(np.float64)  # row j = south-up
    gx = np.clip(xy[:, 0] / res - 0.5, 0.0, cols - 1)
    gy = np.clip(xy[:, 1] / res - 0.5, 0.0, rows - 1)
    i0 = np.minimum(np.floor(gx).astype(int), max(cols - 2, 0))
    j0 = np.minimum(np.floor(gy).astype(int), max(rows - 2, 0))
    i1 = np.minimum(i0 + 1, cols - 1)
    j1 = np.minimum(j0 + 1, rows - 1)
    tx, ty = gx - i0, gy - j0
    top = h[j0, i0] * (1 - tx) + h[j0, i1] * tx
    bot = h[j1, i0] * (1 - tx) + h[j1, i1] * tx
    return top * (1 - ty) + bot * ty


def camera_rays(T_world_cam: npt.NDArray[np.float64], K: npt.NDArray[np.float64], width: int, height: int) -> npt.NDArray[np.float64]:
    """World directions ``R @ K^-1 @ (u, v, 1)`` of every pixel, float64 (height, width, 3):
    a ray point at parameter ``t`` has optical-frame depth ``t``."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    cam = pix @ np.linalg.inv(K).T
    return cam @ T_world_cam[:3, :3].T


def plane_depth(T_world_cam: npt.NDArray[np.float64], K: npt.NDArray[np.float64], width: int, height: int,
                a: float, b: float, c: float) -> npt.NDArray[np.float64]:
    """Optical-frame depth (m) of the plane ``z = a x + b y + c`` per pixel, float64
    (height, width); ``+inf`` where the ray does not meet the plane in front of the camera."""
    d = camera_rays(T_world_cam, K, width, height)
    o = T_world_cam[:3, 3]
    denom = d[..., 2] - a * d[..., 0] - b * d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a * o[0] + b * o[1] + c - o[2]) / denom
    return np.where(t > 0, t, np.inf)


def look_at(eye: npt.ArrayLike, yaw: float, pitch: float = 0.0) -> npt.NDArray[np.float64]:
    """``T_world_cam`` of a camera at ``eye`` whose optical axis has heading ``yaw`` (rad,
    counter-clockwise from east) and is pitched down by ``pitch`` (rad), with no roll."""
    fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, np.asarray(eye, dtype=np.float64)
    return T
