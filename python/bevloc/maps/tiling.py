"""Chips and cells cut out of an ``AerialMap`` at world positions, by the Rust tiling kernels.

Layout (the BEV layout of ``rust/src/lib.rs``): a chip of ``S`` pixels at world ``(x, y)`` and
heading ``yaw`` (radians, counter-clockwise from grid east) is ``(S, S, C)`` float32 with
``chip[i, j]`` the map at the body-frame point (FLU, metres)
``((i + 0.5 - S/2) * r, (j + 0.5 - S/2) * r)``, ``r`` = the chip resolution (default the map's):
``i`` runs forward, ``j`` left; at yaw 0, ``i`` runs east and ``j`` north.

Off-map policy: a robot position outside the map's bounds raises ``OutOfBoundsError`` (naming
the position and the bounds). A chip or crop that only partly covers the map is padded with 0
and ``valid`` is False there; ``valid`` is also False where the map itself has no data (nodata /
mask), where those samples are 0 as well. Nothing outside the image is ever read.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .. import _core
from ..errors import InvalidValueError, OutOfBoundsError, ShapeError
from .aerial import AerialMap, Georeferenced, as_points

__all__ = ["Cells", "Chips", "extract_cells", "extract_chips", "rotate_crop"]

#: A sample counts as data when invalid map pixels carry less than this share of its weight.
_MASK_TOLERANCE = 1e-6
_mask_images: weakref.WeakKeyDictionary[AerialMap, np.ndarray] = weakref.WeakKeyDictionary()


class Chips(NamedTuple):
    #: (B, S, S, C) float32 samples (u8 maps keep their 0-255 scale).
    images: np.ndarray
    #: (B, S, S) bool, False where padded off the map or over nodata.
    valid: np.ndarray


class Cells(NamedTuple):
    #: (N, S_cell, S_cell, C) float32 map-aligned cells, N = per_axis ** 2.
    images: np.ndarray
    #: (N, 2) float64 world (x, y) metres of each cell's centre.
    centers: np.ndarray
    #: (N, S_cell, S_cell) bool validity, as for chips.
    valid: np.ndarray
    #: cells per axis; cell (a, b) (a east, b north) is at flat index a * per_axis + b.
    per_axis: int


def _require_inside(m: Georeferenced, xy: np.ndarray, name: str) -> None:
    inside = m.contains(xy)
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        where = f"{name}[{k}]" if len(xy) > 1 else name
        raise OutOfBoundsError(f"{where} = ({xy[k, 0]:.3f}, {xy[k, 1]:.3f}) m lies outside the map: {m.describe_bounds()}")


def _scale(m: Georeferenced, chip_resolution: float | None) -> float:
    if chip_resolution is None:
        return 1.0
    r = float(chip_resolution)
    if not (np.isfinite(r) and r > 0):
        raise InvalidValueError(f"chip_resolution: must be finite and > 0 m/px, got {chip_resolution}")
    return r / m.resolution


def _pixels(m: Georeferenced, uv: np.ndarray, radius_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The pixels the kernels sample around ``uv`` (N, 2) within ``radius_px``: (image, uv in that
    image, its uint8 valid mask (H, W, 1) or None when every pixel is valid)."""
    if isinstance(m, AerialMap):
        if not m.has_nodata:
            return m.image, uv, None
        mask = _mask_images.get(m)
        if mask is None:
            mask = m.valid.astype(np.uint8)[:, :, None]
            _mask_images[m] = mask
        return m.image, uv, mask
    r = float(radius_px) + 2.0
    u0, v0 = (int(np.floor(float(uv[:, k].min()) - r)) for k in (0, 1))
    u1, v1 = (int(np.ceil(float(uv[:, k].max()) + r)) + 1 for k in (0, 1))
    img, ok = m.read_window(u0, v0, u1, v1)
    local = uv - np.array([u0, v0], np.float64)
    return img, local, (None if ok.all() else ok.astype(np.uint8)[:, :, None])


def _mask_nodata(mask: np.ndarray | None, centers_px: np.ndarray, yaws: np.ndarray, size: int, scale: float,
                 chips: np.ndarray, valid: np.ndarray) -> None:
    """Clear ``valid`` (and zero the samples) where the bilinear footprint touches nodata."""
    if mask is None:
        return
    weight, _ = _core.extract_chips(mask, centers_px, yaws, size, scale)
    valid &= weight[..., 0] >= 1.0 - _MASK_TOLERANCE
    chips[~valid] = 0.0


def extract_chips(
    aerial_map: Georeferenced,
    xy: npt.ArrayLike,
    yaws: npt.ArrayLike,
    size: int,
    chip_resolution: float | None = None,
) -> Chips:
    """Chips of ``size`` x ``size`` pixels centred at world ``xy`` (B, 2) metres with headings
    ``yaws`` (B,) radians; ``chip_resolution`` metres per chip pixel (default: the map's).
    Raises ``OutOfBoundsError`` when a centre lies outside the map."""
    p = as_points(xy, "xy")
    y = np.atleast_1d(np.asarray(yaws, dtype=np.float64))
    if y.shape != (len(p),):
        raise ShapeError(f"yaws: expected shape ({len(p)},) (one per row of xy), got {y.shape}")
    _require_inside(aerial_map, p, "xy")
    scale = _scale(aerial_map, chip_resolution)
    uv = aerial_map.world_to_pixel(p)
    image, uv, mask = _pixels(aerial_map, uv, 0.5 * np.sqrt(2.0) * int(size) * scale)
    chips, valid = _core.extract_chips(image, uv, y, int(size), scale)
    _mask_nodata(mask, uv, y, int(size), scale, chips, valid)
    return Chips(chips, valid)


def rotate_crop(aerial_map: Georeferenced, xy: npt.ArrayLike, yaw: float, size: int) -> Chips:
    """The ``size`` x ``size`` crop around world ``xy`` (2,) rotated into heading ``yaw``:
    ``images`` (S, S, C), ``valid`` (S, S) — one chip at the map's resolution."""
    p = as_points(xy, "xy")
    if len(p) != 1:
        raise ShapeError(f"xy: expected one point (2,), got {len(p)} rows")
    chips = extract_chips(aerial_map, p, [float(yaw)], size)
    return Chips(chips.images[0], chips.valid[0])


def extract_cells(
    aerial_map: Georeferenced,
    xy: npt.ArrayLike,
    crop_size: int,
    cell_size: int,
    stride: int | None = None,
) -> Cells:
    """Split the map-aligned ``crop_size`` px crop centred at world ``xy`` (2,) into cells of
    ``cell_size`` px every ``stride`` px (default ``cell_size``: non-intersecting cells).

    Per axis ``n = (crop_size - cell_size) // stride + 1`` cells (the paper: 378 px, 32 px -> 11),
    centred on ``xy``. Cell images use the yaw-0 chip layout (``i`` east, ``j`` north)."""
    p = as_points(xy, "xy")
    if len(p) != 1:
        raise ShapeError(f"xy: expected one point (2,), got {len(p)} rows")
    _require_inside(aerial_map, p, "xy")
    uv_all = aerial_map.world_to_pixel(p)
    image, uv_local, mask = _pixels(aerial_map, uv_all, 0.5 * np.sqrt(2.0) * int(crop_size))
    uv = uv_local[0]
    cells, centers_px, valid = _core.extract_cells(
        image, (float(uv[0]), float(uv[1])), int(crop_size), int(cell_size), None if stride is None else int(stride)
    )
    n = int(round(np.sqrt(len(centers_px))))
    _mask_nodata(mask, centers_px, np.zeros(len(centers_px)), int(cell_size), 1.0, cells, valid)
    centers_px = centers_px + (uv_all[0] - uv)  # back to the map's pixel frame
    return Cells(cells, aerial_map.pixel_to_world(centers_px), valid, n)
