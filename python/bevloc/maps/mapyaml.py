"""Image + YAML sidecar maps in the ROS ``map_server`` style, extended with a georeference.

::

    image: map.png            # path relative to the YAML file (PNG or JPEG)
    resolution: 0.3           # metres per pixel
    origin: [0.0, 0.0, 0.0]   # map-frame pose (x, y, yaw) of the LOWER-LEFT pixel's outer corner
    negate: 0                 # map_server's occupancy keys, written so ROS tools accept the file;
    occupied_thresh: 0.65     #   bevloc ignores them
    free_thresh: 0.196
    crs: EPSG:26914           # extension: projected CRS of the world frame
    crs_origin: [485900.0, 5205627.0]  # extension: CRS (easting, northing) of that same corner
    nodata: 0                 # extension (optional): band value marking missing pixels
    valid_mask: map.valid.png # extension (optional): 8-bit mask, nonzero = valid

With ``crs`` the world frame of the loaded ``AerialMap`` is the CRS (the corner at
``crs_origin``); without it, the world frame is map_server's map frame (the corner at
``origin[:2]``). ``yaw`` must be 0: bevloc maps are north-up.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ..errors import MapError
from .._atomic import write_bytes_atomic
from .aerial import AerialMap

__all__ = ["load_yaml_map", "save_yaml_map"]


def _read_image(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise MapError(f"{what}: image file not found: {path}")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MapError(f"{what}: cannot decode image {path}")
    if img.dtype != np.uint8:
        raise MapError(f"{what}: {path} has {img.dtype} pixels; PNG/JPEG maps must be 8-bit")
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def _pair(doc: dict[str, Any], key: str, n: int, path: Path) -> list[float]:
    v = doc.get(key)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise MapError(f"{path}: '{key}' must be a list of {n} numbers, got {v!r}")
    try:
        out = [float(x) for x in v]
    except (TypeError, ValueError) as e:
        raise MapError(f"{path}: '{key}' must be a list of {n} numbers, got {v!r}") from e
    if not np.isfinite(out).all():
        raise MapError(f"{path}: '{key}' must be finite, got {v!r}")
    return out


def load_yaml_map(path: str | Path) -> AerialMap:
    """Read a map_server-style YAML and its image (see the module docs)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"map file not found: {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise MapError(f"{path}: not valid YAML: {e}") from e
    if not isinstance(doc, dict):
        raise MapError(f"{path}: expected a mapping with image, resolution and origin")
    missing = [k for k in ("image", "resolution", "origin") if k not in doc]
    if missing:
        raise MapError(f"{path}: missing required key(s) {missing}")
    try:
        res = float(doc["resolution"])
    except (TypeError, ValueError) as e:
        raise MapError(f"{path}: 'resolution' must be a number of metres per pixel, got {doc['resolution']!r}") from e
    if not (np.isfinite(res) and res > 0):
        raise MapError(f"{path}: 'resolution' must be > 0 metres per pixel, got {res}")
    x, y, yaw = _pair(doc, "origin", 3, path)
    if abs(yaw) > 1e-12:
        raise MapError(f"{path}: origin yaw is {yaw} rad; only north-up maps (yaw 0) are supported")
    image = _read_image(path.parent / str(doc["image"]), f"{path}: image")
    crs = doc.get("crs")
    if crs is not None:
        x, y = _pair(doc, "crs_origin", 2, path)
    elif "crs_origin" in doc:
        raise MapError(f"{path}: 'crs_origin' is given without 'crs'")
    valid = None
    if doc.get("valid_mask") is not None:
        mask = _read_image(path.parent / str(doc["valid_mask"]), f"{path}: valid_mask")
        if mask.ndim != 2 or mask.shape != image.shape[:2]:
            raise MapError(f"{path}: valid_mask must be a single-band {image.shape[:2]} image, got {mask.shape}")
        valid = mask > 0
    nodata = doc.get("nodata")
    top_left = (x, y + image.shape[0] * res)
    if crs is not None and _needs_reprojection(crs, res, top_left, image.shape[1], image.shape[0], path):
        from .raster import reproject_array

        return reproject_array(image, valid, res, top_left, crs, nodata, what=str(path))
    try:
        return AerialMap(image=image, resolution=res, top_left=top_left, crs=crs, nodata=nodata, valid=valid)
    except (MapError, ValueError, TypeError) as e:
        raise MapError(f"{path}: {e}") from e


def _needs_reprojection(crs: Any, res: float, top_left: tuple[float, float], w: int, h: int, path: Path) -> bool:
    """The sidecar's CRS does not measure true metres here (EPSG:3857, degrees, ...)."""
    from rasterio.transform import Affine

    from .crs import as_crs, footprint_lonlat, working_crs

    c = as_crs(crs, f"{path}: crs")
    return working_crs(c, footprint_lonlat(c, Affine(res, 0.0, top_left[0], 0.0, -res, top_left[1]), w, h)) is not None


def _encode_png(img: np.ndarray, what: str) -> bytes:
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise MapError(f"{what}: PNG encoding failed")
    return buf.tobytes()


def save_yaml_map(aerial_map: AerialMap, path: str | Path, map_frame_origin: tuple[float, float] = (0.0, 0.0)) -> Path:
    """Write ``<stem>.png`` (lossless) and the YAML sidecar at ``path``, each atomically, the YAML
    last (so a reader never sees it pointing at a missing image). Returns the YAML path.

    ``map_frame_origin``: the map-frame (x, y) written as ``origin`` — where map_server places
    the lower-left corner; the CRS position of that corner goes to ``crs_origin``. A map without
    CRS is written in its own frame (``origin`` = its lower-left corner, no ``crs`` keys).
    PNG holds 1, 3 (RGB) or 4 (RGBA; a 4th band such as NIR is stored as alpha) uint8 bands.
    """
    m, path = aerial_map, Path(path)
    if m.image.dtype != np.uint8 or m.channels not in (1, 3, 4):
        raise MapError(f"{path}: PNG maps hold 1, 3 or 4 uint8 bands; this map has {m.channels} {m.image.dtype} band(s) (use a GeoTIFF)")
    x_min, y_min, _, _ = m.bounds
    img_path = path.with_suffix(".png")
    doc: dict[str, Any] = {"image": img_path.name, "resolution": m.resolution}
    if m.crs is None:
        doc["origin"] = [x_min, y_min, 0.0]
    else:
        doc["origin"] = [float(map_frame_origin[0]), float(map_frame_origin[1]), 0.0]
    doc.update(negate=0, occupied_thresh=0.65, free_thresh=0.196)
    if m.crs is not None:
        epsg = m.crs.to_epsg()
        doc["crs"] = f"EPSG:{epsg}" if epsg is not None else m.crs.to_wkt()
        doc["crs_origin"] = [x_min, y_min]
    if m.nodata is not None:
        doc["nodata"] = m.nodata
    implied = AerialMap(m.image, m.resolution, m.top_left, None, m.nodata).valid
    img = np.asarray(m.image)
    write_bytes_atomic(img_path, _encode_png(img[:, :, 0] if m.channels == 1 else img, str(img_path)))
    if not np.array_equal(implied, m.valid):
        mask_path = path.with_suffix(".valid.png")
        write_bytes_atomic(mask_path, _encode_png(np.where(m.valid, 255, 0).astype(np.uint8), str(mask_path)))
        doc["valid_mask"] = mask_path.name
    write_bytes_atomic(path, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None).encode())
    return path
