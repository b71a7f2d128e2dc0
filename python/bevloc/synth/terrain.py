"""Gentle terrain height and raster helpers shared by the world generator.

Raster convention (the renderer's, see the synth contract): a raster ``a`` of shape ``(H, W)``
with resolution ``res`` covering a world of ``H * res`` x ``W * res`` metres has ``a[r, c]`` at
the world point ``x = (c + 0.5) * res``, ``y = (H - r - 0.5) * res`` (row 0 = north edge).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["fbm", "make_height", "sample_bilinear", "world_to_rc", "raster_shape"]


def raster_shape(size: float, res: float) -> tuple[int, int]:
    """(H, W) of a square raster covering ``size`` metres at ``res`` m/px."""
    n = max(2, int(round(size / res)))
    return n, n


def fbm(rng: np.random.Generator, shape: tuple[int, int], scale_px: float, octaves: int = 4,
        persistence: float = 0.5) -> np.ndarray:
    """Fractal value noise in ~[-1, 1], float32 ``shape``; ``scale_px`` is the largest feature
    size in pixels. Each octave is a random lattice upsampled bicubically."""
    h, w = shape
    out = np.zeros(shape, np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cell = max(1.0, scale_px / (2**o))
        gh, gw = int(np.ceil(h / cell)) + 3, int(np.ceil(w / cell)) + 3
        lattice = rng.standard_normal((gh, gw)).astype(np.float32)
        up = cv2.resize(lattice, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
        oy, ox = rng.integers(0, max(1, up.shape[0] - h)), rng.integers(0, max(1, up.shape[1] - w))
        out += amp * up[oy:oy + h, ox:ox + w]
        total += amp
        amp *= persistence
    out /= total
    return np.clip(out / (2.5 * out.std() + 1e-6), -1.0, 1.0)


def make_height(rng: np.random.Generator, size: float, res: float, relief: float) -> np.ndarray:
    """Terrain height (m), float32 (H, W): rolling hills with ``relief`` m peak to peak, with
    features from ~400 m down to ~25 m (TartanDrive-like gentle slopes, a few degrees)."""
    shape = raster_shape(size, res)
    n = fbm(rng, shape, scale_px=400.0 / res, octaves=5, persistence=0.45)
    n -= n.min()
    return (n * (relief / max(float(n.max()), 1e-6))).astype(np.float32)


def world_to_rc(xy: np.ndarray, shape: tuple[int, int], res: float) -> np.ndarray:
    """Continuous (row, col) of world points (N, 2) in a raster (pixel centres at integers)."""
    h = shape[0]
    xy = np.asarray(xy, np.float64)
    return np.stack([h - xy[:, 1] / res - 0.5, xy[:, 0] / res - 0.5], axis=1)


def sample_bilinear(raster: np.ndarray, res: float, xy: np.ndarray) -> np.ndarray:
    """Bilinear sample of a (H, W) raster at world points (N, 2) -> (N,) float64; edge-clamped."""
    rc = world_to_rc(xy, raster.shape[:2], res)
    h, w = raster.shape[:2]
    r = np.clip(rc[:, 0], 0.0, h - 1.0)
    c = np.clip(rc[:, 1], 0.0, w - 1.0)
    r0 = np.minimum(np.floor(r).astype(np.int64), h - 2)
    c0 = np.minimum(np.floor(c).astype(np.int64), w - 2)
    fr, fc = r - r0, c - c0
    a = raster.astype(np.float64, copy=False)
    top = a[r0, c0] * (1 - fc) + a[r0, c0 + 1] * fc
    bot = a[r0 + 1, c0] * (1 - fc) + a[r0 + 1, c0 + 1] * fc
    return top * (1 - fr) + bot * fr
