"""Maps larger than memory: ``RasterMap`` reads windows on demand through a bounded block cache and
gives the same chips and cells as the in-memory ``AerialMap`` of the same file."""

from __future__ import annotations

import numpy as np
import pytest

from bevloc import errors
from bevloc.maps import AerialMap, extract_cells, extract_chips, load_map, save_geotiff
from bevloc.maps.raster import RasterMap


@pytest.fixture(scope="module")
def tif(tmp_path_factory):
    rng = np.random.default_rng(11)
    img = rng.integers(0, 256, (700, 900, 3)).astype(np.uint8)
    valid = np.ones((700, 900), bool)
    valid[100:180, 600:700] = False  # a nodata hole
    m = AerialMap(img, 0.3, (600_000.0, 4_400_000.0), "EPSG:32617", valid=valid)
    path = tmp_path_factory.mktemp("raster") / "map.tif"
    save_geotiff(m, path)
    return path


def test_large_rasters_stay_on_disk(tif):
    small = load_map(tif)
    big = load_map(tif, max_in_memory_mb=0.1)
    assert isinstance(small, AerialMap) and isinstance(big, RasterMap)
    assert (big.width, big.height, big.channels, big.resolution, big.top_left) == (small.width, small.height, 3, 0.3, small.top_left)
    assert big.crs == small.crs and big.has_nodata
    with pytest.raises(errors.MapError, match="read from disk on demand"):
        big.image  # noqa: B018


@pytest.mark.parametrize("window", [(0, 0, 64, 64), (500, 300, 1000, 760), (-20, -30, 40, 10), (850, 650, 950, 720)])
def test_windows_match_the_in_memory_map(tif, window):
    small = load_map(tif)
    big = RasterMap(tif, block=128, cache_mb=1)
    a, va = small.read_window(*window)
    b, vb = big.read_window(*window)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(va, vb)


def test_chips_and_cells_are_the_same(tif):
    # equal to float32 rounding: the kernels see window-relative pixel coordinates
    small = load_map(tif)
    big = RasterMap(tif, block=128, cache_mb=1)
    rng = np.random.default_rng(2)
    x0, y0, x1, y1 = small.bounds
    xy = np.column_stack([rng.uniform(x0, x1, 40), rng.uniform(y0, y1, 40)])
    xy[0] = [x0 + 1.0, y1 - 1.0]  # a chip running off the corner
    xy[1] = small.pixel_to_world([650, 140])[0]  # inside the hole
    yaw = rng.uniform(-np.pi, np.pi, 40)
    for res in (None, 0.5):
        a = extract_chips(small, xy, yaw, 48, chip_resolution=res)
        b = extract_chips(big, xy, yaw, 48, chip_resolution=res)
        np.testing.assert_allclose(a.images, b.images, rtol=0, atol=1e-3)
        np.testing.assert_array_equal(a.valid, b.valid)
    assert not a.valid[1, 20:28, 20:28].any() and not a.valid[0].all()
    for c in (xy[2], xy[1], [x0 + 3.0, y0 + 3.0]):
        ca, cb = extract_cells(small, c, 96, 32), extract_cells(big, c, 96, 32)
        np.testing.assert_allclose(ca.images, cb.images, rtol=0, atol=1e-3)
        np.testing.assert_array_equal(ca.valid, cb.valid)
        np.testing.assert_allclose(ca.centers, cb.centers)


def test_block_cache_is_bounded(tif):
    big = RasterMap(tif, block=64, cache_mb=0.1)
    assert big.max_blocks == 6
    for u in range(0, 900, 64):
        big.read_window(u, 0, u + 64, 64)
    assert len(big._cache) == big.max_blocks
    reads = big.reads
    big.read_window(832, 0, 896, 64)  # the last block read is still cached
    assert big.reads == reads


def test_reopens_after_fork(tif):
    import multiprocessing as mp

    global _FORKED
    _FORKED = big = RasterMap(tif, block=128)
    want = big.read_window(10, 10, 50, 50)[0]  # opened (and cached) in the parent
    with mp.get_context("fork").Pool(1) as pool:  # the child inherits the open map
        got = pool.apply(_read_in_child)
    np.testing.assert_array_equal(got, want)


_FORKED = None


def _read_in_child():
    _FORKED._cache.clear()
    return _FORKED.read_window(10, 10, 50, 50)[0]


def test_truncated_raster_fails_on_read_with_the_file_name(tmp_path, tif):
    data = tif.read_bytes()
    cut = tmp_path / "cut.tif"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    try:
        big = RasterMap(cut, block=128)
    except errors.MapError as e:  # GDAL may notice when opening
        assert "cut.tif" in str(e)
        return
    with pytest.raises(errors.MapError, match="cut.tif.*truncated or damaged"):
        big.read_window(0, 600, 900, 700)
