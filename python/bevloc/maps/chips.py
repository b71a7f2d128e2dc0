"""Robot-aligned aerial chips for the fine network: their geometry and cutting (numpy, no torch).

Chip geometry. A fine chip must show the ground the ground BEV shows: its footprint is the
``GroundConfig.grid``'s x-y extent (``nx * vx`` by ``ny * vy`` metres; the paper's 107 x 0.3 m =
32.1 m) and its centre is the grid's centre expressed in the map (the robot position when the
grid is centred on the robot). It is cut with ``AerialConfig.chip_px`` pixels across at
``extent / chip_px`` metres per pixel, so the fine encoder sees exactly the resolution it is fed
(no resize). The BEV layout of chips (axis 1 forward, axis 2 left) is the BEV's. Non-square grids
use the larger extent (chips are square). Chips are float32 RGB in [0, 1], channels first.

The geometry of a model (``chip_geometry(model_cfg)``) needs its ``ModelConfig`` and so lives
above the models layer, in ``bevloc.matching.chips``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tiling import extract_chips

__all__ = ["ChipGeometry", "cut_chips", "to_chw"]


@dataclass(frozen=True)
class ChipGeometry:
    """Where and how fine chips are cut relative to a robot pose."""

    size_px: int  #: chip side in pixels (= AerialConfig.chip_px of the fine encoder)
    resolution: float  #: metres per chip pixel (= grid extent / size_px)
    center_body: tuple[float, float] = (0.0, 0.0)  #: grid centre in the body frame (FLU), m


def cut_chips(aerial_map, geometry: ChipGeometry, xy: np.ndarray, yaws: np.ndarray, size_px: int | None = None) -> np.ndarray:
    """Robot-aligned chips for robot poses xy [N x 2] m, yaws [N] rad at ``geometry`` (its centre
    offset and resolution; ``size_px`` pixels across, default ``geometry.size_px``) ->
    [N x 3 x size x size] float32 in [0, 1]."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
    c, s = np.cos(yaws), np.sin(yaws)
    bx, by = geometry.center_body
    centers = xy + np.stack([c * bx - s * by, s * bx + c * by], axis=1)
    size = geometry.size_px if size_px is None else int(size_px)
    scale = 1.0 / 255.0 if aerial_map.dtype == np.uint8 else 1.0
    return to_chw(extract_chips(aerial_map, centers, yaws, size, chip_resolution=geometry.resolution).images, scale)


def to_chw(images: np.ndarray, scale: float) -> np.ndarray:
    """(N, S, S, C) map samples -> (N, 3, S, S) float32 in [0, 1] (first three channels)."""
    return np.ascontiguousarray(images[..., :3].transpose(0, 3, 1, 2) * scale, dtype=np.float32)
