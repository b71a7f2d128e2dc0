"""``AerialMap``: a north-up aerial image with its georeference.

Frames and conventions (``rust/src/lib.rs``):

* **World** = the map's projected CRS (e.g. UTM): x = easting, y = northing, metres, float64.
  A map loaded from a YAML sidecar without ``crs`` uses the sidecar's own map frame instead.
* **Pixels** ``(u, v)`` = (column, row); the centre of pixel ``(u, v)`` is at integer ``(u, v)``;
  u grows east, v grows south (north-up images only).
* ``T_world_pixel`` maps homogeneous pixel coordinates ``(u, v, 1)`` to ``(x, y, 1)``:
  ``x = x0 + res * (u + 0.5)``, ``y = y0 - res * (v + 0.5)`` with ``(x0, y0) = top_left``, the world
  position of the upper-left outer corner of pixel ``(0, 0)`` (GDAL's geotransform origin).
* Yaw in the world frame is counter-clockwise from grid east. In a UTM CRS grid north differs
  from true north by the meridian convergence (up to ~2 deg at a zone edge).
* ``crs`` is the *working* CRS (metric, true to scale); ``native_crs`` the file's, which may
  differ (EPSG:3857, 4326, ...: see ``bevloc.maps.crs`` for when and why a map is reprojected).

Two classes share these frames (``Georeferenced``): ``AerialMap`` holds its pixels in memory;
``bevloc.maps.raster.RasterMap`` reads windows of a raster on disk on demand (maps larger than
memory). Pixel access for both goes through ``read_window``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from pyproj import CRS

from ..errors import DtypeError, EmptyInputError, InvalidValueError, MapError, ShapeError
from .crs import PoseConverter, as_crs, footprint_lonlat, is_metric, point_scale, transformer

__all__ = ["AerialMap", "Georeferenced", "as_points"]

_WGS84 = CRS.from_epsg(4326)


def as_points(xy: npt.ArrayLike, name: str) -> np.ndarray:
    """``xy`` as a finite float64 ``(N, 2)`` array (a single ``(2,)`` point becomes ``(1, 2)``)."""
    a = np.asarray(xy, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == 2:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise ShapeError(f"{name}: expected shape (N, 2) or (2,), got {a.shape}")
    if not np.isfinite(a).all():
        bad = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise InvalidValueError(f"{name}: row {bad} is not finite: {tuple(a[bad])}")
    return a


def _as_crs(crs: Any) -> CRS | None:
    """The working CRS of a map: projected, in metres (``bevloc.maps.crs``)."""
    if crs is None:
        return None
    c = as_crs(crs)
    if not c.is_projected:
        raise MapError(f"crs: {c.to_string()} is not a projected CRS; maps need metric easting/northing "
                       "(load_map reprojects geographic and scaled maps to UTM)")
    if not is_metric(c):
        units = sorted({a.unit_name for a in c.axis_info[:2]})
        raise MapError(f"crs: {c.to_string()} axes are in {units}, expected metres")
    return c


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class Georeferenced(ABC):
    """World <-> pixel <-> lat/lon frames of a north-up map of square pixels. Subclasses provide
    ``height``, ``width``, ``channels``, ``dtype``, ``resolution``, ``top_left``, ``crs``,
    ``native_crs``, ``has_nodata`` and ``read_window``."""

    resolution: float
    top_left: tuple[float, float]
    crs: CRS | None
    native_crs: CRS | None

    @property
    @abstractmethod
    def height(self) -> int:
        """Rows of the map's pixel grid."""

    @property
    @abstractmethod
    def width(self) -> int:
        """Columns of the map's pixel grid."""

    @abstractmethod
    def read_window(self, u0: int, v0: int, u1: int, v1: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``[v0:v1, u0:u1]`` as ((h, w, C) image, (h, w) valid), zero / False off the map."""

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) in world metres: the outer edges of the image."""
        x0, y0 = self.top_left
        return x0, y0 - self.height * self.resolution, x0 + self.width * self.resolution, y0

    @property
    def T_world_pixel(self) -> np.ndarray:
        """(3, 3) float64 affine: homogeneous pixel (u, v, 1) -> world (x, y, 1)."""
        r, (x0, y0) = self.resolution, self.top_left
        return np.array([[r, 0.0, x0 + 0.5 * r], [0.0, -r, y0 - 0.5 * r], [0.0, 0.0, 1.0]])

    @property
    def T_pixel_world(self) -> np.ndarray:
        """(3, 3) float64 affine: world (x, y, 1) -> pixel (u, v, 1)."""
        return np.linalg.inv(self.T_world_pixel)

    # --- transforms ---------------------------------------------------------------------------
    def world_to_pixel(self, xy: npt.ArrayLike) -> np.ndarray:
        """World (N, 2) metres -> continuous pixel (N, 2) ``(u, v)``, pixel centres at integers."""
        p = as_points(xy, "xy")
        x0, y0 = self.top_left
        return np.stack([(p[:, 0] - x0) / self.resolution - 0.5, (y0 - p[:, 1]) / self.resolution - 0.5], axis=1)

    def pixel_to_world(self, uv: npt.ArrayLike) -> np.ndarray:
        """Pixel (N, 2) ``(u, v)`` -> world (N, 2) metres."""
        p = as_points(uv, "uv")
        x0, y0 = self.top_left
        return np.stack([x0 + (p[:, 0] + 0.5) * self.resolution, y0 - (p[:, 1] + 0.5) * self.resolution], axis=1)

    def _require_crs(self, what: str) -> CRS:
        if self.crs is None:
            raise MapError(f"{what}: this map has no CRS (a local map frame), so lat/lon are undefined")
        return self.crs

    def latlon_to_world(self, lat: npt.ArrayLike, lon: npt.ArrayLike) -> np.ndarray:
        """WGS84 latitude/longitude in degrees (N,) -> world (N, 2) metres, through pyproj."""
        crs = self._require_crs("latlon_to_world")
        la, lo = np.atleast_1d(np.asarray(lat, np.float64)), np.atleast_1d(np.asarray(lon, np.float64))
        if la.shape != lo.shape or la.ndim != 1:
            raise ShapeError(f"lat, lon: expected two (N,) arrays of equal length, got {la.shape} and {lo.shape}")
        if not (np.isfinite(la).all() and np.isfinite(lo).all() and (np.abs(la) <= 90).all()):
            raise InvalidValueError("lat, lon: expected finite degrees with |lat| <= 90")
        x, y = transformer(_WGS84, crs).transform(lo, la)
        return np.stack([np.asarray(x, np.float64), np.asarray(y, np.float64)], axis=1)

    def world_to_latlon(self, xy: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """World (N, 2) metres -> (lat (N,), lon (N,)) WGS84 degrees, through pyproj."""
        crs = self._require_crs("world_to_latlon")
        p = as_points(xy, "xy")
        lon, lat = transformer(crs, _WGS84).transform(p[:, 0], p[:, 1])
        return np.asarray(lat, np.float64), np.asarray(lon, np.float64)

    # --- CRS conversions ----------------------------------------------------------------------
    @property
    def reprojected(self) -> bool:
        """True when the map was reprojected on load (its file CRS is not the working CRS)."""
        return self.native_crs is not None and self.crs is not None and self.native_crs != self.crs

    def _other_crs(self, other: Any, what: str) -> CRS:
        if other is None:
            if self.crs is None:
                raise MapError(f"{what}: this map has no CRS (a local map frame)")
            return self.native_crs or self.crs
        self._require_crs(what)
        return as_crs(other, what)

    def to_crs(self, crs: Any = None) -> PoseConverter:
        """Converter from the working CRS to ``crs`` (default: the map's native/file CRS)."""
        if crs is None and self.crs is None:
            return PoseConverter.local()
        return PoseConverter(self._require_crs("to_crs"), self._other_crs(crs, "output crs"))

    def from_crs(self, crs: Any = None) -> PoseConverter:
        """Converter from ``crs`` (default: the map's native/file CRS) to the working CRS."""
        if crs is None and self.crs is None:
            return PoseConverter.local()
        return PoseConverter(self._other_crs(crs, "input crs"), self._require_crs("from_crs"))

    # --- extent -------------------------------------------------------------------------------
    def contains(self, xy: npt.ArrayLike, margin_m: float = 0.0) -> np.ndarray:
        """(N,) bool: the points lie inside the image's outer edges shrunk by ``margin_m`` metres."""
        p = as_points(xy, "xy")
        x_min, y_min, x_max, y_max = self.bounds
        m = float(margin_m)
        return (p[:, 0] >= x_min + m) & (p[:, 0] <= x_max - m) & (p[:, 1] >= y_min + m) & (p[:, 1] <= y_max - m)

    def describe_bounds(self) -> str:
        """The bounds as text for error messages, with the CRS."""
        x_min, y_min, x_max, y_max = self.bounds
        crs = self.crs.to_string() if self.crs is not None else "local map frame"
        if self.reprojected:
            crs += f", reprojected from {self.native_crs.to_string()}"
        return f"x in [{x_min:.2f}, {x_max:.2f}] m, y in [{y_min:.2f}, {y_max:.2f}] m ({crs})"


#: the largest |k - 1| an in-memory map's CRS may have (looser than the loader's
#: ``SCALE_TOLERANCE``, so that synthetic maps at made-up UTM coordinates stay valid; Web Mercator
#: beyond 8 degrees of latitude is refused)
_CONSTRUCT_SCALE_TOLERANCE = 0.01


def _require_true_scale(crs: CRS, res: float, tl: tuple[float, float], width: int, height: int) -> None:
    """A map held in ``crs`` must measure (nearly) true metres: see ``_CONSTRUCT_SCALE_TOLERANCE``."""
    from rasterio.transform import Affine

    try:
        lonlat = footprint_lonlat(crs, Affine(res, 0.0, tl[0], 0.0, -res, tl[1]), width, height)
    except MapError:
        return  # outside the CRS's area of use (a synthetic map at made-up coordinates)
    k = point_scale(crs, lonlat[:, 0], lonlat[:, 1])
    if np.all(np.isfinite(k)) and float(np.max(np.abs(k - 1.0))) > _CONSTRUCT_SCALE_TOLERANCE:
        k = float(np.max(k))
        raise MapError(f"crs: {crs.to_string()} is not true to scale over this map (point scale {k:.4f}: one of its "
                       "metres is not a ground metre); load the file with bevloc.maps.load_map, which reprojects it")


def _check_georeference(resolution: float, top_left: Any) -> tuple[float, tuple[float, float]]:
    res = float(resolution)
    if not (np.isfinite(res) and res > 0):
        raise InvalidValueError(f"resolution: must be finite and > 0 m/px, got {resolution}")
    tl = tuple(float(t) for t in top_left)
    if len(tl) != 2 or not all(np.isfinite(tl)):
        raise InvalidValueError(f"top_left: expected two finite metres (x, y), got {top_left}")
    return res, tl  # type: ignore[return-value]


@dataclass(frozen=True, eq=False)
class AerialMap(Georeferenced):
    """A georeferenced, north-up aerial image held in memory. Arrays are stored read-only."""

    #: (H, W, C) pixels, uint8 (RGB or more bands, e.g. NAIP's R, G, B, NIR) or float32.
    image: np.ndarray
    #: ground sampling distance in metres per pixel (square pixels).
    resolution: float
    #: world (x, y) in metres of the upper-left outer corner of pixel (0, 0).
    top_left: tuple[float, float]
    #: projected metric CRS of the world frame (anything pyproj accepts: CRS, 26914,
    #: "EPSG:26914"); None for a map in a local metric frame without georeference (lat/lon
    #: methods then raise).
    crs: CRS | None = None
    #: nodata value of the bands (a pixel whose every band equals it is invalid), or None.
    nodata: float | None = None
    #: (H, W) bool, True where the pixel holds data; None = derive from ``nodata`` (else all True).
    valid: np.ndarray | None = field(default=None)
    #: the CRS of the file the map came from, when it was reprojected into ``crs`` on load
    #: (outputs are converted back to it); None = the same as ``crs``.
    native_crs: CRS | None = None

    def __post_init__(self) -> None:
        img = np.asarray(self.image)
        if img.ndim == 2:
            img = img[:, :, None]
        if img.ndim != 3:
            raise ShapeError(f"image: expected shape (H, W, C), got {img.shape}")
        if img.dtype not in (np.uint8, np.float32):
            raise DtypeError(f"image: expected dtype uint8 or float32, got {img.dtype}")
        if 0 in img.shape:
            raise EmptyInputError(f"image: must not be empty, got shape {img.shape}")
        res, tl = _check_georeference(self.resolution, self.top_left)
        nodata = None if self.nodata is None else float(self.nodata)
        if self.valid is None:
            if nodata is None:
                valid = np.ones(img.shape[:2], dtype=bool)
            elif np.isnan(nodata):
                valid = ~np.isnan(img).all(axis=2)
            else:
                valid = ~(img == nodata).all(axis=2)
        else:
            valid = np.asarray(self.valid)
            if valid.shape != img.shape[:2]:
                raise ShapeError(f"valid: expected shape {img.shape[:2]} (H, W of image), got {valid.shape}")
            if valid.dtype != np.bool_:
                raise DtypeError(f"valid: expected dtype bool, got {valid.dtype}")
        crs = _as_crs(self.crs)
        if crs is not None:
            _require_true_scale(crs, res, tl, img.shape[1], img.shape[0])
        native = None if self.native_crs is None else as_crs(self.native_crs, "native_crs")
        object.__setattr__(self, "image", _readonly(img))
        object.__setattr__(self, "resolution", res)
        object.__setattr__(self, "top_left", tl)
        object.__setattr__(self, "crs", crs)
        object.__setattr__(self, "native_crs", None if native == crs else native)
        object.__setattr__(self, "nodata", nodata)
        object.__setattr__(self, "valid", _readonly(valid))
        object.__setattr__(self, "_has_nodata", not bool(valid.all()))

    # --- shape ------------------------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def channels(self) -> int:
        return int(self.image.shape[2])

    @property
    def dtype(self) -> np.dtype:
        return self.image.dtype

    @property
    def has_nodata(self) -> bool:
        """Some pixel is invalid (nodata / masked)."""
        return bool(self._has_nodata)  # type: ignore[attr-defined]

    def read_window(self, u0: int, v0: int, u1: int, v1: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``[v0:v1, u0:u1]`` (any integers; zero and invalid off the image) as
        ((v1-v0, u1-u0, C) image, (v1-v0, u1-u0) valid). A view when inside the image."""
        return _slice_window(self.image, self.valid, u0, v0, u1, v1)


def _slice_window(image: np.ndarray, valid: np.ndarray, u0: int, v0: int, u1: int, v1: int) -> tuple[np.ndarray, np.ndarray]:
    h, w = image.shape[:2]
    if u1 <= u0 or v1 <= v0:
        raise ShapeError(f"window: empty or inverted ({u0}, {v0}) - ({u1}, {v1})")
    if u0 >= 0 and v0 >= 0 and u1 <= w and v1 <= h:
        return image[v0:v1, u0:u1], valid[v0:v1, u0:u1]
    img = np.zeros((v1 - v0, u1 - u0, image.shape[2]), image.dtype)
    ok = np.zeros((v1 - v0, u1 - u0), bool)
    a0, a1, b0, b1 = max(u0, 0), min(u1, w), max(v0, 0), min(v1, h)
    if a1 > a0 and b1 > b0:
        img[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = image[b0:b1, a0:a1]
        ok[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = valid[b0:b1, a0:a1]
    return img, ok
