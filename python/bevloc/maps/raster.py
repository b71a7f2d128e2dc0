"""Rasters on disk as maps: any CRS in true metres, and maps larger than memory.

``RasterSource`` opens a GeoTIFF / VRT / any GDAL raster with rasterio and decides the working
frame (``bevloc.maps.crs``): the file as it is when it is north-up, metric and true to scale,
else a ``WarpedVRT`` to the UTM zone of its centre (or to its own CRS when only the geotransform
is rotated or sheared). Its ``read`` returns a pixel window of that frame with GDAL's dataset
mask (nodata, alpha, internal masks, the area outside a warped footprint).

``RasterMap`` is a map that stays on disk: ``read_window`` assembles windows from blocks of
``block`` x ``block`` pixels kept in a bounded LRU cache (``cache_mb``), so localizing on a
40000 x 40000 px orthomosaic needs no more memory than on a small map. ``load_geotiff`` returns
an in-memory ``AerialMap`` for rasters below ``max_in_memory_mb`` and a ``RasterMap`` above.

Every read error (a truncated or damaged file) is a ``MapError`` naming the file. A
``RasterMap`` reopens its file after a ``fork`` (GDAL handles are not shared between processes).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS

from ..errors import MapError, ShapeError
from .aerial import Georeferenced
from .crs import as_crs, is_metric, transformer, working_crs

__all__ = ["RasterMap", "RasterSource"]

_WGS84 = CRS.from_epsg(4326)


def _footprint_lonlat(crs: CRS, transform: Any, width: int, height: int) -> np.ndarray:
    """(N, 2) lon/lat degrees of a 5 x 5 lattice over the raster's footprint."""
    f = np.linspace(0.0, 1.0, 5)
    cols, rows = np.meshgrid(f * width, f * height)
    x = transform.c + transform.a * cols + transform.b * rows
    y = transform.f + transform.d * cols + transform.e * rows
    lon, lat = transformer(crs, _WGS84).transform(x.ravel(), y.ravel())
    out = np.column_stack([np.asarray(lon, np.float64), np.asarray(lat, np.float64)])
    if not np.isfinite(out).all():
        raise MapError(f"the raster's footprint has no longitude/latitude in {crs.to_string()}")
    return out


def _north_up_square(t: Any) -> bool:
    return t.b == 0.0 and t.d == 0.0 and t.a > 0 and t.e < 0 and bool(np.isclose(t.a, -t.e, rtol=1e-9, atol=0.0))


class RasterSource:
    """An open raster in the working frame. ``channels``: 0-based bands to keep (default all)."""

    def __init__(self, path: str | Path, channels: Sequence[int] | None = None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"map file not found: {self.path}")
        self._channels = None if channels is None else [int(c) for c in channels]
        self._lock = threading.Lock()
        self._open()

    # --- opening -----------------------------------------------------------------------------
    def _open(self) -> None:
        import rasterio
        from rasterio.enums import Resampling
        from rasterio.errors import RasterioError
        from rasterio.vrt import WarpedVRT

        p = self.path
        try:
            ds = rasterio.open(p)
        except RasterioError as e:
            raise MapError(f"{p}: not a readable raster: {e}") from e
        try:
            if ds.crs is None:
                raise MapError(f"{p}: the raster has no CRS; bevloc needs a georeferenced map")
            if ds.count == 0 or ds.width == 0 or ds.height == 0:
                raise MapError(f"{p}: the raster is empty ({ds.width} x {ds.height} px, {ds.count} bands)")
            native = as_crs(ds.crs.to_wkt(), f"{p}: crs")
            t = ds.transform
            if t.is_identity or (t.a == 0 and t.b == 0):
                raise MapError(f"{p}: the raster has no geotransform (identity); bevloc needs a georeferenced map")
            count = ds.count
            idx = list(range(count)) if self._channels is None else self._channels
            if not idx or any(c < 0 or c >= count for c in idx):
                raise MapError(f"channels: expected 0-based band indices in [0, {count}), got {list(idx)}")
            work = working_crs(native, _footprint_lonlat(native, t, ds.width, ds.height))
            if work is None and not _north_up_square(t):
                work = native  # metric and true to scale, but rotated, sheared or non-square pixels
            self.native_crs = native
            self.bands = [c + 1 for c in idx]
            self.nodata = self._common_nodata(ds, idx)
            self._ds, self._vrt = ds, None
            src = ds
            if work is not None:
                has_mask = any(ds.nodatavals[c] is not None for c in range(count)) or any(
                    "alpha" in str(ci).lower() for ci in ds.colorinterp)
                self._vrt = WarpedVRT(ds, crs=work.to_wkt(), resampling=Resampling.bilinear, add_alpha=not has_mask)
                src = self._vrt
                if not _north_up_square(src.transform):
                    res = min(abs(src.transform.a), abs(src.transform.e))
                    self._vrt.close()
                    self._vrt = WarpedVRT(ds, crs=work.to_wkt(), resampling=Resampling.bilinear, add_alpha=not has_mask,
                                          resolution=res)
                    src = self._vrt
            self._src = src
            self.crs = native if work is None else work
            st = src.transform
            self.resolution = float(st.a)
            self.top_left = (float(st.c), float(st.f))
            self.width, self.height = int(src.width), int(src.height)
            raw = np.dtype(ds.dtypes[idx[0]])
            self.dtype = np.dtype(np.uint8) if all(np.dtype(ds.dtypes[c]) == np.uint8 for c in idx) else np.dtype(np.float32)
            self._raw_dtype = raw
            self._pid = os.getpid()
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _common_nodata(ds: Any, idx: list[int]) -> float | None:
        vals = {ds.nodatavals[c] for c in idx}
        return vals.pop() if len(vals) == 1 else None

    def close(self) -> None:
        for h in (getattr(self, "_vrt", None), getattr(self, "_ds", None)):
            if h is not None:
                h.close()
        self._vrt = self._ds = None

    def _ensure_open(self) -> None:
        if getattr(self, "_pid", None) != os.getpid() or self._ds is None:
            self._open()

    @property
    def reprojected(self) -> bool:
        return self._vrt is not None

    @property
    def channels(self) -> int:
        return len(self.bands)

    @property
    def nbytes(self) -> int:
        """Bytes of the whole raster in the working frame, as bevloc would hold it."""
        return self.width * self.height * self.channels * self.dtype.itemsize

    # --- reading -----------------------------------------------------------------------------
    def read(self, col0: int, row0: int, cols: int, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """The window of ``rows`` x ``cols`` pixels at (row0, col0), inside the raster, as
        ((rows, cols, C) image, (rows, cols) bool valid)."""
        from rasterio.errors import RasterioError
        from rasterio.windows import Window

        if cols <= 0 or rows <= 0 or col0 < 0 or row0 < 0 or col0 + cols > self.width or row0 + rows > self.height:
            raise ShapeError(f"{self.path}: window ({col0}, {row0}) + ({cols}, {rows}) is not inside {self.width} x {self.height}")
        win = Window(col0, row0, cols, rows)
        with self._lock:
            self._ensure_open()
            try:
                data = self._src.read(self.bands, window=win)
                mask = self._src.dataset_mask(window=win) > 0
            except RasterioError as e:
                raise MapError(f"{self.path}: cannot read pixels (rows {row0}..{row0 + rows}, columns {col0}..{col0 + cols}); "
                               f"the file is truncated or damaged: {e}") from e
        image = np.ascontiguousarray(np.moveaxis(data, 0, -1))
        if image.dtype != self.dtype:
            image = image.astype(self.dtype)
        return image, mask

    def read_all(self) -> tuple[np.ndarray, np.ndarray]:
        return self.read(0, 0, self.width, self.height)


class RasterMap(Georeferenced):
    """A map read from disk on demand (see the module doc); the interface of ``AerialMap`` except
    for the whole-image arrays ``image`` / ``valid``, which it does not hold."""

    def __init__(self, path: str | Path, channels: Sequence[int] | None = None, cache_mb: float = 128.0,
                 block: int = 512, source: RasterSource | None = None) -> None:
        self.source = source or RasterSource(path, channels)
        s = self.source
        if not is_metric(s.crs):
            raise MapError(f"{s.path}: working CRS {s.crs.to_string()} is not metric")
        self.path = s.path
        self.resolution, self.top_left, self.crs = s.resolution, s.top_left, s.crs
        self.native_crs = s.native_crs if s.native_crs != s.crs else None
        self.nodata = s.nodata
        self.block = int(block)
        block_bytes = self.block * self.block * (s.channels * s.dtype.itemsize + 1)
        self.max_blocks = max(4, int(cache_mb * 2**20 // block_bytes))
        self._cache: OrderedDict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._cache_lock = threading.Lock()
        self.reads = 0  #: blocks read from disk (cache misses)
        self._has_nodata: bool | None = None

    @property
    def height(self) -> int:
        return self.source.height

    @property
    def width(self) -> int:
        return self.source.width

    @property
    def channels(self) -> int:
        return self.source.channels

    @property
    def dtype(self) -> np.dtype:
        return self.source.dtype

    @property
    def image(self) -> np.ndarray:
        raise MapError(f"{self.path}: this map is read from disk on demand ({self.width} x {self.height} px); "
                       "use read_window(u0, v0, u1, v1) for its pixels")

    @property
    def valid(self) -> np.ndarray:
        raise MapError(f"{self.path}: this map is read from disk on demand; use read_window(...)[1] for its mask")

    @property
    def has_nodata(self) -> bool:
        """Whether the raster can hold invalid pixels (nodata, a mask, a warped footprint); True
        unless the file declares none. Per-pixel validity comes from ``read_window``."""
        if self._has_nodata is None:
            s = self.source
            ds = s._ds
            self._has_nodata = bool(s.reprojected or s.nodata is not None or
                                    any(f.name != "all_valid" for flags in ds.mask_flag_enums for f in flags))
        return self._has_nodata

    def _block(self, bi: int, bj: int) -> tuple[np.ndarray, np.ndarray]:
        key = (bi, bj)
        with self._cache_lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                return hit
        b = self.block
        c0, r0 = bj * b, bi * b
        got = self.source.read(c0, r0, min(b, self.width - c0), min(b, self.height - r0))
        for a in got:
            a.flags.writeable = False
        with self._cache_lock:
            self.reads += 1
            self._cache[key] = got
            while len(self._cache) > self.max_blocks:
                self._cache.popitem(last=False)
        return got

    def read_window(self, u0: int, v0: int, u1: int, v1: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``[v0:v1, u0:u1]`` (zero and invalid off the raster) from cached blocks."""
        u0, v0, u1, v1 = int(u0), int(v0), int(u1), int(v1)
        if u1 <= u0 or v1 <= v0:
            raise ShapeError(f"window: empty or inverted ({u0}, {v0}) - ({u1}, {v1})")
        img = np.zeros((v1 - v0, u1 - u0, self.channels), self.dtype)
        ok = np.zeros((v1 - v0, u1 - u0), bool)
        a0, a1, r0, r1 = max(u0, 0), min(u1, self.width), max(v0, 0), min(v1, self.height)
        if a1 <= a0 or r1 <= r0:
            return img, ok
        b = self.block
        for bi in range(r0 // b, (r1 - 1) // b + 1):
            for bj in range(a0 // b, (a1 - 1) // b + 1):
                bimg, bok = self._block(bi, bj)
                y0, x0 = bi * b, bj * b
                ys, ye = max(r0, y0), min(r1, y0 + bimg.shape[0])
                xs, xe = max(a0, x0), min(a1, x0 + bimg.shape[1])
                img[ys - v0:ye - v0, xs - u0:xe - u0] = bimg[ys - y0:ye - y0, xs - x0:xe - x0]
                ok[ys - v0:ye - v0, xs - u0:xe - u0] = bok[ys - y0:ye - y0, xs - x0:xe - x0]
        return img, ok

    def close(self) -> None:
        self.source.close()
        self._cache.clear()
