"""``load_map`` / ``save_map``: one entry point for GeoTIFF and map_server-style PNG + YAML maps."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..errors import MapError
from .aerial import AerialMap
from .raster import RasterMap
from .geotiff import load_geotiff, save_geotiff
from .mapyaml import load_yaml_map, save_yaml_map

__all__ = ["load_map", "save_map"]

_TIFF = {".tif", ".tiff", ".vrt"}
_YAML = {".yaml", ".yml"}


def load_map(path: str | Path, channels: Sequence[int] | None = None,
             max_in_memory_mb: float | None = None) -> AerialMap | RasterMap:
    """Load an aerial map from a GeoTIFF or GDAL VRT mosaic (``.tif``/``.tiff``/``.vrt``, any CRS,
    see ``load_geotiff``) or a map_server YAML sidecar (``.yaml``/``.yml``, see
    ``bevloc.maps.mapyaml``). Rasters over ``max_in_memory_mb`` stay on disk (``RasterMap``).

    ``channels``: 0-based bands to keep (e.g. ``(0, 1, 2)`` = RGB of a 4-band NAIP tile); default
    all. Raises ``FileNotFoundError`` for a missing file and ``MapError`` for an unusable one
    (no georeference, a truncated or damaged raster, bad sidecar).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in _TIFF:
        return load_geotiff(path, channels, max_in_memory_mb)
    if suffix in _YAML:
        m = load_yaml_map(path)
        if channels is None:
            return m
        idx = [int(c) for c in channels]
        if not idx or any(c < 0 or c >= m.channels for c in idx):
            raise MapError(f"channels: expected 0-based band indices in [0, {m.channels}), got {idx}")
        return AerialMap(m.image[:, :, idx], m.resolution, m.top_left, m.crs, m.nodata, m.valid)
    raise MapError(f"{path}: unknown map format '{path.suffix}'; expected .tif/.tiff/.vrt or .yaml/.yml")


def save_map(
    aerial_map: AerialMap,
    tif_path: str | Path,
    yaml_path: str | Path | None = None,
    map_frame_origin: tuple[float, float] = (0.0, 0.0),
) -> tuple[Path, Path]:
    """Write the map as a GeoTIFF at ``tif_path`` and as PNG + YAML at ``yaml_path`` (default: the
    GeoTIFF's path with ``.yaml``; the PNG takes the YAML's stem), every file atomically.

    Both files describe the same pixel <-> world transform; ``map_frame_origin`` is the
    map_server ``origin`` (x, y) written in the YAML (see ``save_yaml_map``). Returns
    ``(tif_path, yaml_path)``. Needs a map with a CRS and 1, 3 or 4 uint8 bands; use
    ``save_geotiff`` / ``save_yaml_map`` directly for other maps.
    """
    tif = Path(tif_path)
    yml = tif.with_suffix(".yaml") if yaml_path is None else Path(yaml_path)
    if tif.suffix.lower() not in _TIFF:
        raise MapError(f"tif_path: expected a .tif/.tiff path, got {tif}")
    if yml.suffix.lower() not in _YAML:
        raise MapError(f"yaml_path: expected a .yaml/.yml path, got {yml}")
    if aerial_map.crs is None:
        raise MapError(f"{tif}: a GeoTIFF needs a CRS; this map is in a local frame (use save_yaml_map)")
    if aerial_map.image.dtype.name != "uint8" or aerial_map.channels not in (1, 3, 4):
        raise MapError(
            f"{yml}: PNG maps hold 1, 3 or 4 uint8 bands; this map has {aerial_map.channels} "
            f"{aerial_map.image.dtype} band(s) (use save_geotiff)"
        )
    return save_geotiff(aerial_map, tif), save_yaml_map(aerial_map, yml, map_frame_origin)
