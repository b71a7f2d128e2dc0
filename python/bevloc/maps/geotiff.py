"""GeoTIFF maps through rasterio: rasters in any CRS in (true metres), compressed GeoTIFFs out."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import MapError
from .._atomic import atomic_path
from .aerial import AerialMap
from .raster import RasterMap, RasterSource

__all__ = ["load_geotiff", "save_geotiff"]


#: rasters larger than this (bytes, in the working frame) stay on disk as a ``RasterMap``.
MAX_IN_MEMORY_MB = 1024.0


def load_geotiff(path: str | Path, channels: Sequence[int] | None = None,
                 max_in_memory_mb: float | None = None, cache_mb: float = 128.0) -> AerialMap | RasterMap:
    """Read a GeoTIFF, VRT mosaic or any georeferenced GDAL raster as a map in true metres.

    Any CRS pyproj understands: a north-up raster in a metric, true-to-scale CRS (UTM, national
    grids) is used as it is; anything else (EPSG:3857 / 3395, geographic degrees, feet, rotated or
    sheared geotransforms) is reprojected to the UTM zone of its centre (``bevloc.maps.crs``).
    ``channels``: 0-based band indices to keep (e.g. ``(0, 1, 2)`` for NAIP's RGB), default all.
    uint8 rasters stay uint8, other types become float32. The valid mask is GDAL's dataset mask
    (nodata, an alpha band, an internal mask, the area outside a warped footprint).

    Rasters up to ``max_in_memory_mb`` (default ``MAX_IN_MEMORY_MB``) are read into an
    ``AerialMap``; larger ones are a ``RasterMap`` read in cached blocks (``cache_mb``).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"map file not found: {path}")
    src = RasterSource(path, channels)
    limit = MAX_IN_MEMORY_MB if max_in_memory_mb is None else float(max_in_memory_mb)
    if src.nbytes > limit * 2**20:
        return RasterMap(path, cache_mb=cache_mb, source=src)
    native = src.native_crs if src.reprojected else None
    try:
        image, mask = src.read_all()
    finally:
        src.close()
    try:
        return AerialMap(image=image, resolution=src.resolution, top_left=src.top_left, crs=src.crs,
                         nodata=src.nodata, valid=mask, native_crs=native)
    except MapError as e:
        raise MapError(f"{path}: {e}") from e


def _color_interp(channels: int) -> list[object]:
    """Red, green, blue for the first three bands of a >= 3-band map, gray for one band, and
    'undefined' for the rest (a 4th band such as NIR is data, not alpha)."""
    from rasterio.enums import ColorInterp

    if channels < 3:
        return [ColorInterp.gray] + [ColorInterp.undefined] * (channels - 1)
    return [ColorInterp.red, ColorInterp.green, ColorInterp.blue] + [ColorInterp.undefined] * (channels - 3)


def save_geotiff(aerial_map: AerialMap, path: str | Path) -> Path:
    """Write the map as a deflate-compressed GeoTIFF with its CRS, nodata and (when not implied by
    nodata) an internal valid mask, atomically. Returns the path."""
    import rasterio
    from rasterio.transform import Affine

    m, path = aerial_map, Path(path)
    if m.crs is None:
        raise MapError(f"{path}: a GeoTIFF needs a CRS; this map is in a local frame (save it as PNG + YAML)")
    x0, y0 = m.top_left
    profile = {
        "driver": "GTiff",
        "height": m.height,
        "width": m.width,
        "count": m.channels,
        "dtype": m.image.dtype.name,
        "crs": rasterio.crs.CRS.from_wkt(m.crs.to_wkt()),
        "transform": Affine(m.resolution, 0.0, x0, 0.0, -m.resolution, y0),
        "nodata": m.nodata,
        "compress": "deflate",
        "predictor": 2 if m.image.dtype == np.uint8 else 3,
        "interleave": "pixel",
        "photometric": "RGB" if m.channels >= 3 and m.image.dtype == np.uint8 else "MINISBLACK",
    }
    if m.height >= 256 and m.width >= 256:
        profile.update(tiled=True, blockxsize=256, blockysize=256)
    implied = AerialMap(m.image, m.resolution, m.top_left, None, m.nodata).valid
    # The mask must live inside the file: a sidecar .msk would keep the temporary name.
    with atomic_path(path) as tmp, rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True):
        with rasterio.open(tmp, "w", **profile) as ds:
            ds.write(np.moveaxis(np.asarray(m.image), -1, 0))
            ds.colorinterp = _color_interp(m.channels)
            if not np.array_equal(implied, m.valid):
                ds.write_mask(np.where(m.valid, 255, 0).astype(np.uint8))
    return path
