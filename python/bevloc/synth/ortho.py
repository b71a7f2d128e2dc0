"""Real orthophotos as the ground of a synthetic world: finding places and reading their images.

A *place* is one imaged location with one or more dates:

* a GeoTIFF (any CRS ``bevloc.maps.load_map`` reads; it returns true ground metres),
* a PNG/JPG without georeference, given with its resolution as ``PATH:RES`` (metres per pixel,
  north-up assumed) or with a map_server YAML sidecar ``<stem>.yaml`` next to it (read by
  ``load_map``); such a place is put at an arbitrary UTM position (``LOCAL_CRS``) so that its GPS
  stream has latitudes and longitudes,
* a folder: every ``.tif``/``.tiff`` in it, plus every PNG/JPG with a sidecar. Files named
  ``<name>_<year>_<n>.tif`` (the naip-ca layout, e.g. ``claremont_2016_13.tif``) are the same
  place ``<name>_<n>`` on different dates.

Orthophotos often mark their nodata only by colour (OpenAerialMap crops: pure white or pure
black outside the footprint, no nodata tag): ``read_image`` also treats connected regions of
exactly (0, 0, 0) or (255, 255, 255) larger than ``FILL_MIN_AREA_M2`` as invalid.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError, MapError
from ..maps import load_map

__all__ = ["LOCAL_CRS", "LOCAL_ORIGIN", "PlaceImage", "Place", "parse_source", "discover_places", "read_image"]

LOCAL_CRS = "EPSG:32617"  #: CRS given to an image without georeference (WGS 84 / UTM 17N)
LOCAL_ORIGIN = (585000.0, 4476000.0)  #: its south-west corner there (the procedural world's)
FILL_MIN_AREA_M2 = 4.0  #: a pure black/white region at least this large is nodata
_DATED = re.compile(r"^(?P<name>.+)_(?P<year>(19|20)\d\d)_(?P<n>\d+)$")
_RASTER = {".tif", ".tiff"}
_PICTURE = {".png", ".jpg", ".jpeg"}


@dataclass(frozen=True)
class PlaceImage:
    """One date of a place, in true ground metres, north-up."""

    rgb: np.ndarray  #: (H, W, 3) uint8
    nir: np.ndarray | None  #: (H, W) uint8 near-infrared band, when the file has a 4th band
    valid: np.ndarray  #: (H, W) bool
    resolution: float  #: m/px
    top_left: tuple[float, float]  #: CRS (x, y) of the upper-left outer corner
    crs: str  #: projected CRS (EPSG code or WKT)
    source: str  #: the file it came from


@dataclass(frozen=True)
class Place:
    """A place and the file of each date (``dates`` maps a date label, e.g. the year, to a path;
    a single-date place has one entry labelled ``"single"``)."""

    name: str
    group: str  #: naip-ca: the city; otherwise "ortho" (splits are stratified by group)
    dates: dict[str, Path] = field(default_factory=dict)
    resolution: float | None = None  #: the given m/px of a PNG/JPG (``PATH:RES``)


def parse_source(text: str) -> tuple[Path, float | None]:
    """``PATH`` or ``PATH:RES`` -> (path, resolution or None)."""
    m = re.match(r"^(.*\.(?:png|jpe?g|tiff?)):([0-9.eE+-]+)$", text, re.IGNORECASE)
    if m:
        try:
            res = float(m.group(2))
        except ValueError:
            raise ConfigError(f"--orthophotos: cannot read the resolution of {text!r} (PATH:METRES_PER_PIXEL)") from None
        if not (np.isfinite(res) and res > 0):
            raise ConfigError(f"--orthophotos: resolution in {text!r} must be > 0 m/px")
        return Path(m.group(1)), res
    return Path(text), None


def _sidecar(p: Path) -> Path | None:
    for suf in (".yaml", ".yml"):
        s = p.with_suffix(suf)
        if s.is_file():
            return s
    return None


def discover_places(sources: list[str]) -> list[Place]:
    """The places behind ``--orthophotos`` arguments (see the module docstring), sorted by name."""
    places: dict[str, Place] = {}

    def add_file(p: Path, res: float | None) -> None:
        suf = p.suffix.lower()
        if suf in _PICTURE and res is None and _sidecar(p) is None:
            raise ConfigError(f"{p}: a PNG/JPG has no georeference; give its resolution as {p}:METRES_PER_PIXEL "
                              f"or put a map_server YAML sidecar {p.with_suffix('.yaml').name} next to it")
        if suf not in _PICTURE | _RASTER:
            raise ConfigError(f"{p}: expected a GeoTIFF (.tif/.tiff) or a PNG/JPG orthophoto")
        m = _DATED.match(p.stem)
        if m and suf in _RASTER:
            name = f"{m.group('name')}_{m.group('n')}"
            pl = places.setdefault(name, Place(name, m.group("name"), {}))
            if m.group("year") in pl.dates:
                raise ConfigError(f"{p}: place {name} has two files for {m.group('year')} ({pl.dates[m.group('year')]})")
            pl.dates[m.group("year")] = p
        else:
            if p.stem in places:
                raise ConfigError(f"{p}: two orthophotos named {p.stem!r} ({places[p.stem].dates})")
            places[p.stem] = Place(p.stem, "ortho", {"single": p}, res)

    for text in sources:
        path, res = parse_source(text)
        if path.is_dir():
            files = sorted(q for q in path.iterdir() if q.is_file() and
                           (q.suffix.lower() in _RASTER or (q.suffix.lower() in _PICTURE and _sidecar(q) is not None)))
            explicit = {parse_source(s)[0].resolve() for s in sources}
            files = [q for q in files if q.resolve() not in explicit]  # named on its own elsewhere
            if not files:
                raise ConfigError(f"--orthophotos: {path} holds no GeoTIFF (or PNG/JPG with a YAML sidecar)")
            for q in files:
                add_file(q, None)
        elif path.is_file():
            add_file(path, res)
        else:
            raise ConfigError(f"--orthophotos: {path} does not exist")
    return [places[k] for k in sorted(places)]


def _fill_nodata(rgb: np.ndarray, res: float) -> np.ndarray:
    """(H, W) bool: large connected regions of pure black or pure white (undeclared nodata)."""
    out = np.zeros(rgb.shape[:2], bool)
    min_px = FILL_MIN_AREA_M2 / (res * res)
    for v in (0, 255):
        m = (rgb == v).all(axis=2).astype(np.uint8)
        if not m.any():
            continue
        n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= min_px)
        big = big[big > 0]
        if len(big):
            out |= np.isin(lab, big)
    return out


def _check_metric(crs, path: Path) -> None:
    """A Mercator CRS has metres that are not ground metres: refuse it (``load_map`` is expected
    to hand back true metres, e.g. a UTM reprojection)."""
    from pyproj import CRS

    c = CRS.from_user_input(crs)
    op = c.coordinate_operation
    method = (op.method_name if op is not None else "").lower()
    if "mercator" in method and "transverse" not in method:
        raise MapError(f"{path}: load_map returned the map in {c.name} (Mercator metres are not ground metres: "
                       f"the scale is off by 1/cos(latitude)); a CRS-aware bevloc.maps.load_map is needed")


def read_image(path: Path, resolution: float | None = None) -> PlaceImage:
    """One orthophoto as a ``PlaceImage`` (module docstring)."""
    suf = path.suffix.lower()
    if suf in _PICTURE and resolution is not None:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise MapError(f"{path}: not a readable image")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        h, _ = rgb.shape[:2]
        top_left = (LOCAL_ORIGIN[0], LOCAL_ORIGIN[1] + h * resolution)
        nir, valid, res, crs = None, np.ones(rgb.shape[:2], bool), float(resolution), LOCAL_CRS
    else:
        m = load_map(_sidecar(path) if suf in _PICTURE else path)
        img = np.asarray(m.image)
        if img.dtype != np.uint8:
            raise MapError(f"{path}: expected 8-bit bands for an orthophoto, got {img.dtype}")
        if img.shape[2] < 3:
            raise MapError(f"{path}: expected at least 3 bands (R, G, B), got {img.shape[2]}")
        rgb = np.ascontiguousarray(img[:, :, :3])
        nir = np.ascontiguousarray(img[:, :, 3]) if img.shape[2] >= 4 else None
        valid, res, top_left = np.asarray(m.valid).copy(), float(m.resolution), m.top_left
        if m.crs is None:
            crs = LOCAL_CRS
            top_left = (LOCAL_ORIGIN[0], LOCAL_ORIGIN[1] + rgb.shape[0] * res)
        else:
            _check_metric(m.crs, path)
            epsg = m.crs.to_epsg()
            crs = f"EPSG:{epsg}" if epsg else m.crs.to_wkt()
    valid &= ~_fill_nodata(rgb, res)
    if not valid.any():
        raise MapError(f"{path}: no valid pixel")
    return PlaceImage(rgb, nir, valid, res, (float(top_left[0]), float(top_left[1])), crs, str(path))
