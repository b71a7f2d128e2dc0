"""``bevloc.maps``: AerialMap transforms, GeoTIFF and map_server PNG + YAML loading and saving."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import rasterio
import yaml
from pyproj import Transformer
from rasterio.transform import Affine

from bevloc import errors
from bevloc.maps import AerialMap, load_map, save_geotiff, save_map, save_yaml_map

# The shared data lives next to the repository (<repo>/../shared/data); BEVLOC_DATA overrides it.
DATA_DIR = Path(os.environ.get("BEVLOC_DATA") or Path(__file__).resolve().parents[2].parent / "shared" / "data")
NAIP_DIR = DATA_DIR / "naip"
NAIP = sorted(NAIP_DIR.glob("*.tif")) if NAIP_DIR.is_dir() else []
needs_naip = pytest.mark.skipif(not NAIP, reason=f"real NAIP GeoTIFFs not found in {NAIP_DIR}")


def synthetic(h=48, w=64, c=3, crs="EPSG:32617", res=0.3, dtype=np.uint8, **kw) -> AerialMap:
    rng = np.random.default_rng(h * w + c)
    img = rng.integers(1, 256, (h, w, c)).astype(dtype)
    return AerialMap(img, res, (600_000.25, 4_400_000.75), crs, **kw)


# --- transforms ------------------------------------------------------------------------------
def test_pixel_centres_and_corners():
    m = synthetic()
    x0, y0 = m.top_left
    # Pixel (0, 0)'s centre is half a pixel right of / below the upper-left corner.
    np.testing.assert_allclose(m.pixel_to_world([0.0, 0.0]), [[x0 + 0.15, y0 - 0.15]])
    np.testing.assert_allclose(m.pixel_to_world([-0.5, -0.5]), [[x0, y0]])
    # u grows east, v grows south.
    d = m.pixel_to_world([[1.0, 0.0], [0.0, 1.0]]) - m.pixel_to_world([0.0, 0.0])
    np.testing.assert_allclose(d, [[0.3, 0.0], [0.0, -0.3]], atol=1e-9)
    assert m.bounds == pytest.approx((x0, y0 - 48 * 0.3, x0 + 64 * 0.3, y0))


def test_world_pixel_round_trip_and_matrices():
    m = synthetic()
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(m.bounds[0], m.bounds[2], 50), rng.uniform(m.bounds[1], m.bounds[3], 50)])
    uv = m.world_to_pixel(xy)
    np.testing.assert_allclose(m.pixel_to_world(uv), xy, rtol=0, atol=1e-8)
    hom = np.column_stack([uv, np.ones(50)]) @ m.T_world_pixel.T
    np.testing.assert_allclose(hom[:, :2], xy, atol=1e-8)
    np.testing.assert_allclose(m.T_pixel_world @ m.T_world_pixel, np.eye(3), atol=1e-12)


def test_contains_with_margin():
    m = synthetic()
    x_min, y_min, x_max, y_max = m.bounds
    pts = np.array([[x_min, y_min], [x_max + 0.01, y_min + 1], [x_min + 1, y_max - 1], [x_min + 0.5, y_min + 5]])
    np.testing.assert_array_equal(m.contains(pts), [True, False, True, True])
    np.testing.assert_array_equal(m.contains(pts, margin_m=1.0), [False, False, True, False])


def test_latlon_uses_pyproj():
    m = synthetic(crs=32617)
    lat, lon = np.array([39.74, 39.75]), np.array([-79.83, -79.82])
    xy = m.latlon_to_world(lat, lon)
    want = Transformer.from_crs("EPSG:4326", "EPSG:32617", always_xy=True).transform(lon, lat)
    np.testing.assert_allclose(xy, np.column_stack(want), atol=1e-6)
    back_lat, back_lon = m.world_to_latlon(xy)
    np.testing.assert_allclose(back_lat, lat, atol=1e-9)
    np.testing.assert_allclose(back_lon, lon, atol=1e-9)
    with pytest.raises(errors.MapError, match="no CRS"):
        synthetic(crs=None).latlon_to_world(lat, lon)
    with pytest.raises(errors.ShapeError, match="lat, lon"):
        m.latlon_to_world(lat, lon[:1])


def test_aerial_map_validation():
    img = np.zeros((4, 5, 3), np.uint8)
    with pytest.raises(errors.DtypeError, match="image: expected dtype uint8 or float32, got int64"):
        AerialMap(img.astype(np.int64), 1.0, (0.0, 0.0))
    with pytest.raises(errors.ShapeError, match="image"):
        AerialMap(np.zeros((2, 2, 2, 2), np.uint8), 1.0, (0.0, 0.0))
    with pytest.raises(errors.EmptyInputError, match="image"):
        AerialMap(np.zeros((0, 5, 3), np.uint8), 1.0, (0.0, 0.0))
    with pytest.raises(errors.InvalidValueError, match="resolution"):
        AerialMap(img, 0.0, (0.0, 0.0))
    with pytest.raises(errors.InvalidValueError, match="top_left"):
        AerialMap(img, 1.0, (np.nan, 0.0))
    with pytest.raises(errors.ShapeError, match=r"valid: expected shape \(4, 5\)"):
        AerialMap(img, 1.0, (0.0, 0.0), valid=np.ones((5, 4), bool))
    with pytest.raises(errors.MapError, match="not a projected CRS"):
        AerialMap(img, 1.0, (0.0, 0.0), crs="EPSG:4326")
    with pytest.raises(errors.MapError, match="cannot interpret"):
        AerialMap(img, 1.0, (0.0, 0.0), crs="EPSG:no")
    with pytest.raises(errors.InvalidValueError, match="xy: row 0 is not finite"):
        synthetic().world_to_pixel([np.nan, 1.0])
    with pytest.raises(errors.ShapeError, match="xy"):
        synthetic().world_to_pixel(np.zeros((3, 3)))
    m = AerialMap(img, 1.0, (0.0, 0.0))
    assert not m.image.flags.writeable and not m.valid.flags.writeable
    assert img.flags.writeable  # the caller's array is untouched


def test_nodata_defines_the_valid_mask():
    img = np.full((3, 4, 2), 9, np.uint8)
    img[0, 0] = 0
    img[1, 1, 0] = 0  # one band at nodata is still data
    m = AerialMap(img, 1.0, (0.0, 0.0), nodata=0)
    assert m.valid.sum() == 11 and not m.valid[0, 0] and m.valid[1, 1]
    f = np.ones((2, 2, 1), np.float32)
    f[1, 0] = np.nan
    assert AerialMap(f, 1.0, (0.0, 0.0), nodata=float("nan")).valid.sum() == 3


# --- real NAIP GeoTIFFs ----------------------------------------------------------------------
@needs_naip
def test_load_naip_geotiff():
    path = NAIP[0]
    m = load_map(path)
    assert m.image.shape == (724, 934, 4) and m.image.dtype == np.uint8
    assert m.crs.to_epsg() == 26914 and m.resolution == 5.0 and m.nodata == 0.0
    with rasterio.open(path) as ds:
        assert m.bounds == pytest.approx(tuple(ds.bounds))
        np.testing.assert_array_equal(m.image[..., 2], ds.read(3))
        # rasterio's xy(row, col) is the pixel centre: it must map to integer (u, v) = (col, row).
        rows, cols = np.array([0, 100, 723]), np.array([0, 500, 933])
        xs, ys = ds.xy(rows, cols)
    np.testing.assert_allclose(m.world_to_pixel(np.column_stack([xs, ys])), np.column_stack([cols, rows]), atol=1e-9)
    rgb = load_map(path, channels=(0, 1, 2))
    np.testing.assert_array_equal(rgb.image, m.image[..., :3])
    with pytest.raises(errors.MapError, match="channels"):
        load_map(path, channels=(4,))


@needs_naip
def test_naip_round_trips_through_both_formats(tmp_path):
    m = load_map(NAIP[-1])
    tif, yml = save_map(m, tmp_path / "map.tif")
    assert yml == tmp_path / "map.yaml" and (tmp_path / "map.png").is_file()
    a, b = load_map(tif), load_map(yml)
    for other in (a, b):
        np.testing.assert_array_equal(other.image, m.image)
        np.testing.assert_array_equal(other.valid, m.valid)
        np.testing.assert_allclose(other.T_world_pixel, m.T_world_pixel, rtol=0, atol=1e-9)
        assert other.crs.equals(m.crs) and other.nodata == 0.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.png", "map.tif", "map.yaml"]  # no temp files


# --- synthetic round trips -------------------------------------------------------------------
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_synthetic_round_trip_both_formats(tmp_path, channels):
    m = synthetic(c=channels)
    tif, yml = save_map(m, tmp_path / "w.tif", tmp_path / "sub" / "w.yaml", map_frame_origin=(10.0, -5.0))
    doc = yaml.safe_load(yml.read_text())
    assert doc["origin"] == [10.0, -5.0, 0.0] and doc["crs"] == "EPSG:32617"
    assert doc["crs_origin"] == [m.bounds[0], m.bounds[1]]  # the lower-left outer corner
    a, b = load_map(tif), load_map(yml)
    for other in (a, b):
        np.testing.assert_array_equal(other.image, m.image)
        np.testing.assert_array_equal(other.T_world_pixel, m.T_world_pixel)
        uv = np.array([[0.0, 0.0], [63.0, 47.0], [12.3, 40.9]])
        np.testing.assert_allclose(other.pixel_to_world(uv), m.pixel_to_world(uv), atol=1e-9)


def test_float_and_masked_maps(tmp_path):
    rng = np.random.default_rng(1)
    valid = rng.random((30, 40)) > 0.2
    f = AerialMap(rng.normal(size=(30, 40, 2)).astype(np.float32), 2.0, (321498.0, 4298018.0), 26918, valid=valid)
    g = load_map(save_geotiff(f, tmp_path / "f.tif"))
    np.testing.assert_array_equal(g.image, f.image)
    np.testing.assert_array_equal(g.valid, valid)
    u = synthetic(valid=valid[:, :30].repeat(2, axis=0)[:48, :].repeat(3, axis=1)[:, :64])
    for path in (save_geotiff(u, tmp_path / "u.tif"), save_yaml_map(u, tmp_path / "u.yaml")):
        np.testing.assert_array_equal(load_map(path).valid, u.valid)
    assert (tmp_path / "u.valid.png").is_file()
    with pytest.raises(errors.MapError, match="PNG maps hold 1, 3 or 4 uint8 bands"):
        save_map(f, tmp_path / "x.tif")
    with pytest.raises(errors.MapError, match="PNG maps hold"):
        save_yaml_map(synthetic(c=2), tmp_path / "x.yaml")


def test_local_map_without_crs(tmp_path):
    m = AerialMap(np.full((10, 20, 3), 5, np.uint8), 0.5, (-3.0, 7.0))
    doc_path = save_yaml_map(m, tmp_path / "local.yaml")
    doc = yaml.safe_load(doc_path.read_text())
    assert doc["origin"] == [-3.0, 2.0, 0.0] and "crs" not in doc
    back = load_map(doc_path)
    assert back.crs is None and back.top_left == (-3.0, 7.0)
    with pytest.raises(errors.MapError, match="needs a CRS"):
        save_geotiff(m, tmp_path / "local.tif")


def test_map_server_yaml_semantics(tmp_path):
    """origin = the lower-left pixel's outer corner: pixel (0, H-1)'s centre is half a pixel
    north-east of it; crs_origin places that corner in the CRS."""
    import cv2

    img = np.zeros((6, 8), np.uint8)
    img[5, 0] = 200  # lower-left pixel
    cv2.imwrite(str(tmp_path / "m.png"), img)
    (tmp_path / "m.yaml").write_text("image: m.png\nresolution: 0.5\norigin: [2.0, 3.0, 0.0]\nnegate: 0\n")
    m = load_map(tmp_path / "m.yaml")
    assert m.channels == 1 and m.image[5, 0, 0] == 200
    np.testing.assert_allclose(m.pixel_to_world([0.0, 5.0]), [[2.25, 3.25]])
    (tmp_path / "g.yaml").write_text("image: m.png\nresolution: 0.5\norigin: [2.0, 3.0, 0.0]\ncrs: EPSG:26914\ncrs_origin: [500000.0, 5200000.0]\n")
    g = load_map(tmp_path / "g.yaml")
    np.testing.assert_allclose(g.pixel_to_world([0.0, 5.0]), [[500000.25, 5200000.25]])


# --- errors ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "body,match",
    [
        ("image: m.png\nresolution: 0.5\norigin: [0, 0, 0.1]\n", "yaw"),
        ("image: m.png\norigin: [0, 0, 0]\n", r"missing required key\(s\) \['resolution'\]"),
        ("image: m.png\nresolution: -1\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.png\nresolution: 1\norigin: [0, 0]\n", "origin"),
        ("image: m.png\nresolution: 1\norigin: [0, 0, 0]\ncrs_origin: [1, 2]\n", "without 'crs'"),
        ("image: m.png\nresolution: 1\norigin: [0, 0, 0]\ncrs: EPSG:26914\n", "crs_origin"),
        ("image: m.png\nresolution: 1\norigin: [0, 0, 0]\ncrs: NOT_A_CRS\ncrs_origin: [1, 2]\n", "cannot interpret"),
        ("image: gone.png\nresolution: 1\norigin: [0, 0, 0]\n", "image file not found"),
        ("- just a list\n", "expected a mapping"),
        ("image: [unclosed\n", "not valid YAML"),
    ],
)
def test_bad_yaml_is_a_map_error(tmp_path, body, match):
    import cv2

    cv2.imwrite(str(tmp_path / "m.png"), np.zeros((4, 4, 3), np.uint8))
    (tmp_path / "bad.yaml").write_text(body)
    with pytest.raises(errors.MapError, match=match):
        load_map(tmp_path / "bad.yaml")


def _write_tif(path, transform, crs="EPSG:26914"):
    with rasterio.open(path, "w", driver="GTiff", height=4, width=5, count=1, dtype="uint8", crs=crs, transform=transform) as ds:
        ds.write(np.ones((1, 4, 5), np.uint8))


# Rotated, south-up, non-square and geographic rasters are reprojected (tests/test_maps_crs.py).
@pytest.mark.parametrize(
    "transform,crs,match",
    [
        (Affine(1.0, 0.0, 0.0, 0.0, -1.0, 0.0), None, "no CRS"),
        (Affine.identity(), "EPSG:26914", "no geotransform"),
    ],
)
def test_bad_geotiff_is_a_map_error(tmp_path, transform, crs, match):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rasterio warns about the odd transforms it is asked to write
        _write_tif(tmp_path / "bad.tif", transform, crs)
    with pytest.raises(errors.MapError, match=match):
        load_map(tmp_path / "bad.tif")


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.tif"):
        load_map(tmp_path / "nope.tif")
    with pytest.raises(FileNotFoundError):
        load_map(tmp_path / "nope.yaml")
    with pytest.raises(errors.MapError, match="unknown map format"):
        load_map(tmp_path / "map.jpg")
    (tmp_path / "junk.tif").write_bytes(b"not a tiff")
    with pytest.raises(errors.MapError, match="not a readable raster"):
        load_map(tmp_path / "junk.tif")


def test_failed_save_leaves_previous_files(tmp_path, monkeypatch):
    import cv2

    m = synthetic()
    tif, yml = save_map(m, tmp_path / "map.tif")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    monkeypatch.setattr(cv2, "imencode", lambda *a, **k: (False, None))
    with pytest.raises(errors.MapError, match="PNG encoding failed"):
        save_map(synthetic(c=3, h=20), tif, yml)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert set(after) == set(before)  # no temporary files left behind
    assert after["map.png"] == before["map.png"] and after["map.yaml"] == before["map.yaml"]
