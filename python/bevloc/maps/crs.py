"""Coordinate reference systems: which frame bevloc localizes in, and conversions out of it.

Design. bevloc matches a metric BEV against the map, so the map must be sampled in true ground
metres. A map whose file CRS is projected, in metres and locally true to scale (UTM, national
grids: point scale factor within ``SCALE_TOLERANCE`` of 1 over the map) is used in its own CRS.
Any other map (EPSG:3857 / 3395 Mercator, whose "metre" is ``cos(lat)`` ground metres;
geographic EPSG:4326 in degrees; feet; a rotated or sheared geotransform) is **reprojected on
load** to the *working CRS*: the UTM zone of the map's centre (or the file CRS itself when only
the geotransform is rotated), on a north-up grid of square pixels, by GDAL's warper (rasterio
``WarpedVRT``, bilinear). Reprojection rather than a local tangent frame with the projection's
scale and convergence, because (a) every kernel downstream (chips, cells, the scan) assumes a
north-up grid of square metric pixels, and a tangent-frame correction would have to reach into
all of them; (b) the scale of Mercator varies by 0.1 % over 3 km of latitude at 38 deg, so one
scale per map is not true metres on a large map, while UTM stays within 0.04-0.1 %; (c) a
``WarpedVRT`` warps only the windows that are read, so it also works for maps larger than
memory.

The *native CRS* is the file's. Outputs (trajectories, registrations) are converted from the
working CRS to the native CRS (or any ``--output-crs``) by ``PoseConverter``; inputs given in the
native CRS (``--initial-position``, ground truth) are converted into the working CRS the same way.
Positions go through pyproj; a heading ``yaw`` (counter-clockwise from grid east) is carried by
transforming a 1 m step along it. In a geographic output CRS the yaw is measured in the local ENU
frame (east = +lon, north = +lat), x/y are longitude/latitude in degrees.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from pyproj import CRS, Proj, Transformer

from ..errors import MapError

__all__ = ["SCALE_TOLERANCE", "PoseConverter", "as_crs", "is_metric", "point_scale", "utm_crs_for", "working_crs"]

#: the largest |k - 1| (point scale factor) of a CRS used without reprojection: UTM is within
#: 0.0004-0.001 inside its zone; Web Mercator at 38 deg latitude is 0.27.
SCALE_TOLERANCE = 2e-3


def as_crs(crs: Any, what: str = "crs") -> CRS:
    """Anything pyproj accepts (``CRS``, EPSG code, ``"EPSG:3857"``, WKT) as a ``CRS``."""
    if isinstance(crs, CRS):
        return crs
    try:
        return CRS.from_user_input(crs)
    except Exception as e:  # pyproj's CRSError; keep its text
        raise MapError(f"{what}: cannot interpret {crs!r} as a coordinate reference system: {e}") from e


@lru_cache(maxsize=64)
def _transformer(src_wkt: str, dst_wkt: str) -> Transformer:
    return Transformer.from_crs(CRS.from_wkt(src_wkt), CRS.from_wkt(dst_wkt), always_xy=True)


def transformer(src: CRS, dst: CRS) -> Transformer:
    """A cached pyproj transformer, x/y (easting/northing, lon/lat) order."""
    return _transformer(src.to_wkt(), dst.to_wkt())


def is_metric(crs: CRS) -> bool:
    """Projected with both horizontal axes in metres."""
    return bool(crs.is_projected) and {a.unit_name for a in crs.axis_info[:2]} <= {"metre", "meter"}


def point_scale(crs: CRS, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """Point scale factors (grid distance / ground distance) of a projected CRS at lon/lat
    (degrees): the larger of the meridional and parallel scales (they agree for a conformal CRS)."""
    f = Proj(crs).get_factors(np.asarray(lon, np.float64), np.asarray(lat, np.float64))
    return np.maximum(np.asarray(f.meridional_scale), np.asarray(f.parallel_scale))


def utm_crs_for(lon: float, lat: float) -> CRS:
    """The WGS84 UTM zone CRS (EPSG:326xx north, 327xx south) containing lon/lat degrees."""
    if not (math.isfinite(lon) and math.isfinite(lat) and abs(lat) <= 84.0):
        raise MapError(f"no UTM zone for lon {lon}, lat {lat} (UTM covers latitudes -80..84 deg)")
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def working_crs(native: CRS, lonlat_samples: np.ndarray) -> CRS | None:
    """The CRS to localize in for a map in ``native`` whose footprint is sampled by
    ``lonlat_samples`` (N, 2) degrees: None when ``native`` is metric and true to scale within
    ``SCALE_TOLERANCE`` at every sample (use it as it is), else the UTM zone of their centre."""
    lon, lat = lonlat_samples[:, 0], lonlat_samples[:, 1]
    if is_metric(native):
        k = point_scale(native, lon, lat)
        if np.all(np.isfinite(k)) and float(np.max(np.abs(k - 1.0))) <= SCALE_TOLERANCE:
            return None
    return utm_crs_for(float(np.mean(lon)), float(np.mean(lat)))


def enu_metres_per_degree(crs: CRS, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Metres per degree of longitude and of latitude at ``lat`` on the ellipsoid of a geographic
    ``crs`` (prime-vertical radius times cos(lat), meridional radius)."""
    e = crs.ellipsoid
    a = e.semi_major_metre if e is not None else 6_378_137.0
    f = 1.0 / e.inverse_flattening if e is not None and e.inverse_flattening else 0.0
    e2 = f * (2.0 - f)
    s2 = np.sin(np.radians(lat)) ** 2
    n = a / np.sqrt(1.0 - e2 * s2)
    m = a * (1.0 - e2) / (1.0 - e2 * s2) ** 1.5
    return np.radians(1.0) * n * np.cos(np.radians(lat)), np.radians(1.0) * m


class PoseConverter:
    """Positions and headings from one CRS to another (identity when they are the same)."""

    def __init__(self, src: CRS | None, dst: CRS | None) -> None:
        self.src, self.dst = src, dst
        self.identity = src is None or dst is None or src == dst
        self._t = None if self.identity else transformer(src, dst)  # type: ignore[arg-type]
        self._dst_geographic = bool(dst is not None and dst.is_geographic and not self.identity)

    @classmethod
    def local(cls) -> PoseConverter:
        """The identity, for a map in a local frame without CRS."""
        return cls(None, None)

    @property
    def name(self) -> str:
        """The output CRS as text (``EPSG:xxxx`` when it has a code)."""
        if self.dst is None:
            return "local map frame"
        code = self.dst.to_epsg()
        return f"EPSG:{code}" if code else self.dst.name

    def points(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) x/y in ``src`` -> (N, 2) in ``dst``."""
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        if self.identity:
            return p.copy()
        x, y = self._t.transform(p[:, 0], p[:, 1])
        out = np.column_stack([np.asarray(x, np.float64), np.asarray(y, np.float64)])
        if not np.isfinite(out).all():
            bad = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
            raise MapError(f"point ({p[bad, 0]:.3f}, {p[bad, 1]:.3f}) has no position in {self.name}")
        return out

    def poses(self, xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) positions and (N,) yaws (rad, counter-clockwise from ``src`` grid east; from east
        in a geographic ``src``) -> the same in ``dst``, by carrying a 1 m probe along the heading."""
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        a = np.asarray(yaw, np.float64).reshape(-1)
        if self.identity:
            return p.copy(), a.copy()
        step = np.column_stack([np.cos(a), np.sin(a)])
        if self.src is not None and self.src.is_geographic:  # 1 m of ENU in degrees
            me, mn = enu_metres_per_degree(self.src, p[:, 1])
            step = step / np.column_stack([me, mn])
        q0 = self.points(p)
        d = self.points(p + step) - q0
        if self._dst_geographic:  # east-north metres in the local ENU frame
            me, mn = enu_metres_per_degree(self.dst, q0[:, 1])  # type: ignore[arg-type]
            d = d * np.column_stack([me, mn])
        return q0, np.arctan2(d[:, 1], d[:, 0])
