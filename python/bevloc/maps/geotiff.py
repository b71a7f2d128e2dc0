"""GeoTIFF maps through rasterio: north-up projected rasters in, compressed GeoTIFFs out."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import MapError
from .._atomic import atomic_path
from .aerial import AerialMap

__all__ = ["load_geotiff", "save_geotiff"]


def _check_transform(path: Path, t: object) -> float:
    """The resolution of a north-up, square-pixel affine ``t``; anything else is a MapError."""
    a, b, d, e = t.a, t.b, t.d, t.e  # type: ignore[attr-defined]
    if b != 0.0 or d != 0.0:
        raise MapError(f"{path}: the geotransform is rotated or sheared (b = {b}, d = {d}); only north-up maps are supported")
    if not (a > 0 and e < 0):
        raise MapError(f"{path}: the geotransform is not north-up (pixel size x = {a}, y = {e}; expected x > 0, y < 0)")
    if not np.isclose(a, -e, rtol=1e-9, atol=0.0):
        raise MapError(f"{path}: pixels are not square ({a} x {-e} m); resample the map first")
    return float(a)


def load_geotiff(path: str | Path, channels: Sequence[int] | None = None) -> AerialMap:
    """Read a north-up GeoTIFF (any projected metric CRS) into an ``AerialMap``.

    ``channels``: 0-based band indices to keep (e.g. ``(0, 1, 2)`` for NAIP's RGB), default all.
    uint8 and float32 rasters keep their dtype; other numeric types become float32. The valid
    mask is GDAL's dataset mask (nodata in every band, an alpha band or an internal mask).
    """
    import rasterio
    from rasterio.errors import RasterioIOError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"map file not found: {path}")
    try:
        ds = rasterio.open(path)
    except RasterioIOError as e:
        raise MapError(f"{path}: not a readable raster: {e}") from e
    with ds:
        if ds.crs is None:
            raise MapError(f"{path}: the GeoTIFF has no CRS; bevloc needs a georeferenced, projected map")
        res = _check_transform(path, ds.transform)
        count = ds.count
        idx = list(range(count)) if channels is None else [int(c) for c in channels]
        if not idx or any(c < 0 or c >= count for c in idx):
            raise MapError(f"channels: expected 0-based band indices in [0, {count}), got {list(idx)}")
        data = ds.read([c + 1 for c in idx])
        mask = ds.dataset_mask() > 0
        nodatas = {ds.nodatavals[c] for c in idx}
        nodata = nodatas.pop() if len(nodatas) == 1 else None
        crs = ds.crs.to_wkt()
        top_left = (float(ds.transform.c), float(ds.transform.f))
    image = np.ascontiguousarray(np.moveaxis(data, 0, -1))
    if image.dtype not in (np.uint8, np.float32):
        image = image.astype(np.float32)
    try:
        return AerialMap(image=image, resolution=res, top_left=top_left, crs=crs, nodata=nodata, valid=mask)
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
