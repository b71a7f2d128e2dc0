"""Worlds from real orthophotos (``bevloc synth --orthophotos`` / ``--preset real``).

Needs the shared aerial data (``<shared data>/aerial``); every test that reads it skips with the
reason when it is absent.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bevloc.errors import ConfigError, MapError
from bevloc.synth.config import RealConfig, preset
from bevloc.synth.landcover import shared_data_dir

AERIAL = shared_data_dir() / "aerial"
NAIP = AERIAL / "naip-ca"
ORTHO = AERIAL / "ortho"
needs_aerial = pytest.mark.skipif(not (NAIP.is_dir() and ORTHO.is_dir()),
                                  reason=f"shared aerial orthophotos not found under {AERIAL}")


def _naip_place(name: str, n: int) -> list[Path]:
    return sorted(NAIP.glob(f"{name}_*_{n}.tif"))


@pytest.fixture(scope="module")
def stats():
    from bevloc.synth.objects import tree_statistics

    return tree_statistics()


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    """Two naip-ca places (three dates each) and the JPG without georeference, a few frames each."""
    if not (NAIP.is_dir() and ORTHO.is_dir()):
        pytest.skip(f"shared aerial orthophotos not found under {AERIAL}")
    from bevloc.synth.realpipeline import generate_real

    out = tmp_path_factory.mktemp("real")
    src = tmp_path_factory.mktemp("src")
    for p in _naip_place("claremont", 13) + _naip_place("riverside", 60):
        (src / p.name).symlink_to(p)
    jpg = ORTHO / "neon_blan_pasture_0.1m_nogeoref.jpg"
    real = RealConfig(frames_train=6, frames_dev=6, max_trajectories=1)
    cfg = preset("standard", seed=3)
    path = generate_real(cfg, real, [str(src), f"{jpg}:0.1"], out, progress=False)
    return out, json.loads(path.read_text()), real


# --- sources -------------------------------------------------------------------------------
@needs_aerial
def test_discover_groups_naip_dates_into_places():
    from bevloc.synth.ortho import discover_places

    places = discover_places([str(NAIP)])
    assert len(places) == 100
    assert all(sorted(p.dates) == ["2016", "2018", "2020"] for p in places)
    assert {p.group for p in places} == {"claremont", "long_beach", "palm_springs", "riverside", "santa_monica"}


@needs_aerial
def test_picture_without_resolution_is_a_config_error():
    from bevloc.synth.ortho import discover_places

    with pytest.raises(ConfigError, match="METRES_PER_PIXEL"):
        discover_places([str(ORTHO / "neon_blan_pasture_0.1m_nogeoref.jpg")])
    with pytest.raises(ConfigError, match="does not exist"):
        discover_places(["/nonexistent/ortho.tif"])


def test_mercator_metres_are_refused():
    from bevloc.synth.ortho import _check_metric

    with pytest.raises(MapError, match="Mercator"):
        _check_metric("EPSG:3395", Path("x.tif"))
    _check_metric("EPSG:32611", Path("x.tif"))  # UTM is fine


@needs_aerial
def test_undeclared_white_nodata_is_invalid():
    from bevloc.synth.ortho import read_image

    img = read_image(ORTHO / "oam_germany_rail_0.07m_epsg3395.tif")
    white = (img.rgb == 255).all(axis=2)
    assert white.mean() > 0.5  # the file's footprint is ~ a third of the square
    assert img.valid[white].mean() < 1e-3  # only specks (< 4 m^2: a bright roof pixel) stay valid
    assert 0.2 < img.valid.mean() < 0.5


# --- splits --------------------------------------------------------------------------------
@needs_aerial
def test_splits_by_place_disjoint_and_stratified():
    from bevloc.synth.ortho import discover_places
    from bevloc.synth.realpipeline import aerial_sources, assign_splits

    places = discover_places(aerial_sources(AERIAL))
    real = RealConfig()
    split = assign_splits(places, real, seed=0)
    assert set(split) == {p.name for p in places}  # every place exactly once (a dict: one split each)
    assert assign_splits(places, real, seed=0) == split  # deterministic
    for g in {p.group for p in places}:
        got = {split[p.name] for p in places if p.group == g}
        assert got == {"train", "val", "dev"}, g
    assert sum(v == "dev" for v in split.values()) == 16
    # another seed shuffles the places, still each in one split
    other = assign_splits(places, real, seed=1)
    assert other != split and set(other.values()) == {"train", "val", "dev"}


# --- generated folder ----------------------------------------------------------------------
def test_generated_layout_and_no_place_in_two_splits(small_set):
    out, doc, _ = small_set
    assert doc["format"] == "bevloc-synth-real/1"
    names = [n for s in ("train", "val", "dev") for n in doc[s]]
    assert len(names) == len(set(names)) == len(doc["places"]) == 3
    seen = {}
    for name, info in doc["places"].items():
        pdoc = json.loads((out / info["dir"] / "splits.json").read_text())
        w = pdoc["world"]
        for t in w["trajectories"].values():
            assert (out / info["dir"] / t["bag"]).exists() and (out / info["dir"] / t["gt"]).is_file()
            seen.setdefault(t["gt"] + name, set()).add(t["split"])
        assert pdoc["place_split"] == info["split"]
    assert all(len(v) == 1 for v in seen.values())
    assert doc["cpu_s"] > 0 and doc["generation_s"] > 0 and doc["disk_bytes"] > 0


def test_cross_date_map_is_the_other_years_file(small_set):
    from bevloc.maps import load_map
    from bevloc.synth.ortho import read_image
    from bevloc.synth.realpipeline import map_image

    out, doc, real = small_set
    info = doc["places"]["claremont_13"]
    gap = info["map"]["domain_gap"]
    assert gap["kind"] == "cross_date" and gap["ground_date"] != gap["map_date"]
    assert info["map"]["source"].endswith(f"claremont_{gap['map_date']}_13.tif")
    assert info["map"]["ground_source"].endswith(f"claremont_{gap['ground_date']}_13.tif")
    m = load_map(out / info["dir"] / "map.tif")
    expect, valid = map_image(read_image(Path(info["map"]["source"])), real.map_resolution)
    np.testing.assert_array_equal(np.asarray(m.image), expect)
    ground, _ = map_image(read_image(Path(info["map"]["ground_source"])), real.map_resolution)
    assert np.abs(np.asarray(m.image).astype(int) - ground).mean() > 3.0  # another year really differs
    assert m.resolution == pytest.approx(real.map_resolution)
    src = read_image(Path(info["map"]["source"]))
    assert m.top_left == pytest.approx(src.top_left)


def test_single_date_map_records_its_appearance_change(small_set):
    out, doc, _ = small_set
    gap = doc["places"]["neon_blan_pasture_0.1m_nogeoref"]["map"]["domain_gap"]
    assert gap["kind"] == "appearance_change"
    assert 0.0 < gap["strength"] <= 1.0 and gap["blur_sigma_m"] > 0


def test_ground_truth_stays_on_valid_map_imagery(small_set):
    from bevloc.trajectory import read_tum
    from bevloc.maps import load_map

    out, doc, real = small_set
    for info in doc["places"].values():
        pdir = out / info["dir"]
        m = load_map(pdir / "map.tif")
        w = json.loads((pdir / "splits.json").read_text())["world"]
        for t in w["trajectories"].values():
            poses = read_tum(pdir / t["gt"])[:, 1:]
            assert m.contains(poses[:, :2], margin_m=real.edge_margin_m - 0.5).all()
            uv = np.round(m.world_to_pixel(poses[:, :2])).astype(int)
            assert np.asarray(m.valid)[uv[:, 1], uv[:, 0]].all()


def test_places_dataset_pools_a_split(small_set):
    from bevloc.data import PlacesDataset, SampleConfig, SynthDataset

    out, doc, _ = small_set
    ds = SynthDataset(out, "train", config=SampleConfig(window=2, crop_size=64, cell_size=32, chip_size=16))
    assert isinstance(ds, PlacesDataset)
    assert ds.places == doc["train"] and len(ds) == sum(len(d) for d in ds.datasets) > 0
    s = ds[len(ds) - 1]
    assert s["rgb"].shape[0] == 2 and s["crop"].shape[:2] == (64, 64)
    assert ds.map_of(len(ds) - 1) is ds.datasets[-1].map
    with pytest.raises(ConfigError, match="'train', 'val' and 'dev'"):
        SynthDataset(out, "test")


# --- the world -----------------------------------------------------------------------------
@needs_aerial
def test_trees_stand_on_vegetation(stats):
    """Crown centres lie on the NDVI vegetation of a naip-ca place, and the crowns have the real
    canopy's heights."""
    from bevloc.synth.ortho import read_image
    from bevloc.synth.realworld import build_real_world, vegetation

    img = read_image(_naip_place("claremont", 13)[0])
    real = RealConfig()
    w, crowns = build_real_world(preset("standard"), real, img, img.valid, stats, 0)
    assert len(crowns) > 50
    veg, _, _ = vegetation(img, w.class_res, real)
    H = veg.shape[0]
    r = np.clip((H - crowns[:, 1] / w.class_res).astype(int), 0, H - 1)
    c = np.clip((crowns[:, 0] / w.class_res).astype(int), 0, veg.shape[1] - 1)
    assert veg[r, c].mean() > 0.95
    assert crowns[:, 3].min() >= stats.heights.min() * 0.9 and crowns[:, 3].max() <= max(stats.heights.max() * 1.1, 7.0 / 0.45)


@needs_aerial
@pytest.mark.parametrize("name", ["neon_bart_forest_track_0.1m_epsg32619.tif", "oam_germany_rail_0.07m_epsg3395.tif"])
def test_drives_stay_on_valid_imagery_and_clear_of_trunks(stats, name):
    """A forest (many trunks) and a photo that is two thirds nodata."""
    from bevloc.synth.ortho import read_image
    from bevloc.synth.realroutes import ROBOT_HALF_WIDTH, plan_fitting_trajectory
    from bevloc.synth.realworld import build_real_world

    img = read_image(ORTHO / name)
    cfg, real = preset("standard"), RealConfig()
    w, _ = build_real_world(cfg, real, img, img.valid, stats, 1)
    trunks = w.trunks()
    for seed in range(3):
        tr = plan_fitting_trajectory(np.random.default_rng(seed), w, 60, cfg.drive)
        assert w.image_valid_at(tr.xy, margin=real.edge_margin_m - 1.0).all()
        d = np.hypot(tr.xy[:, None, 0] - trunks[None, :, 0], tr.xy[:, None, 1] - trunks[None, :, 1]) - trunks[None, :, 2]
        assert d.min() >= ROBOT_HALF_WIDTH
        v = np.hypot(*np.diff(tr.xy, axis=0).T) * cfg.drive.sim_rate
        assert v.max() <= cfg.drive.speed_max * 1.05


@needs_aerial
def test_mercator_photo_and_its_utm_reprojection_render_the_same_ground(tmp_path, stats):
    """The same ground from an EPSG:3395 GeoTIFF (reprojected by ``load_map``) and from that file
    reprojected to UTM beforehand by GDAL: camera views from one CRS pose agree within
    interpolation error, and far better than from a pose 1.5 m away."""
    import rasterio
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    from bevloc import _core
    from bevloc.synth.ortho import read_image
    from bevloc.synth.realworld import SKY, build_real_world
    from bevloc.synth.sensors import T_base_cam, s21_intrinsics

    src_path = ORTHO / "oam_brazil_pasture_0.1m_epsg3395.tif"
    merc = read_image(src_path)
    assert merc.crs.startswith("EPSG:327")  # a UTM zone, in true metres
    utm_path = tmp_path / "utm.tif"
    with rasterio.open(src_path) as src:
        T, W, H = calculate_default_transform(src.crs, merc.crs, src.width, src.height, *src.bounds, resolution=0.1)
        prof = src.profile | {"crs": merc.crs, "transform": T, "width": W, "height": H, "nodata": 0}
        with rasterio.open(utm_path, "w", **prof) as dst:
            for b in range(1, src.count + 1):
                reproject(rasterio.band(src, b), rasterio.band(dst, b), resampling=Resampling.bilinear)
    utm = read_image(utm_path)
    assert utm.crs == merc.crs
    cfg, real = preset("standard"), RealConfig()
    cam = cfg.camera
    K, Tbc = s21_intrinsics(cam.width, cam.height), T_base_cam(cam)

    def ground_scene(img):
        w, _ = build_real_world(cfg, real, img, img.valid, stats, 0)
        flat = np.zeros_like(w.height)
        return _core.Scene(flat, real.height_res, w.albedo, w.albedo_res, np.zeros((0, 12), np.float32), sky=SKY,
                           sun_dir=w.sun, ambient=real.ambient, ground_detail=0.0), w.config.world.crs_origin

    scenes = [ground_scene(merc), ground_scene(utm)]
    centre = np.array([utm.top_left[0] + 0.5 * utm.rgb.shape[1] * utm.resolution,
                       utm.top_left[1] - 0.5 * utm.rgb.shape[0] * utm.resolution])

    def view(k, crs_xy, yaw):
        sc, origin = scenes[k]
        T = np.eye(4)
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T[:2, 3] = crs_xy - np.asarray(origin)
        rgb, _ = sc.render_camera(T @ Tbc, K, cam.width, cam.height, 30.0)
        return rgb[cam.height // 2:].astype(np.float64)  # the ground half

    for yaw in (0.3, 2.0, 4.2):
        a, b = view(0, centre, yaw), view(1, centre, yaw)
        moved = view(1, centre + 1.5 * np.array([np.cos(yaw + 1.0), np.sin(yaw + 1.0)]), yaw)
        same, off = np.abs(a - b).mean(), np.abs(a - moved).mean()
        print(f"yaw {yaw}: mean |difference| {same:.2f} (same pose) vs {off:.2f} (1.5 m away), 0-255")
        assert same < 0.5 * off, (yaw, same, off)
        assert same < 4.0, (yaw, same)


@needs_aerial
def test_appearance_change_scales_with_strength(stats):
    from bevloc.synth.ortho import read_image
    from bevloc.synth.realpipeline import map_image
    from bevloc.synth.realworld import appearance_change, build_real_world

    img = read_image(ORTHO / "neon_blan_pasture_0.1m_nogeoref.jpg", 0.1)
    real = RealConfig()
    _, crowns = build_real_world(preset("standard"), real, img, img.valid, stats, 0)
    base, _ = map_image(img, real.map_resolution)
    diffs = []
    for s in (0.0, 0.5, 1.0):
        out, info = appearance_change(np.random.default_rng(0), base, real.map_resolution, crowns, s, real)
        assert out.shape == base.shape and info["strength"] == s
        diffs.append(np.abs(out.astype(int) - base).mean())
    assert diffs[0] < 0.5 < diffs[1] < diffs[2]
    _, info = appearance_change(np.random.default_rng(0), base, real.map_resolution, crowns, 1.0, real)
    assert info["trees_removed"] == round(real.gap_tree_removal * len(crowns))


def test_real_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="frames_train"):
        RealConfig(frames_train=1)
    with pytest.raises(ConfigError, match="gap_strength"):
        replace(RealConfig(), gap_strength=(0.8, 0.2))


def test_cli_test_frames_set_the_development_drive_length(monkeypatch, tmp_path):
    import argparse

    from bevloc.synth import cli, realpipeline

    seen = {}

    def fake(cfg, real, sources, out, progress):
        seen["real"] = real
        raise SystemExit(0)  # stop before anything is written

    monkeypatch.setattr(realpipeline, "generate_real", fake)
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    with pytest.raises(SystemExit):
        cli.run(p.parse_args([str(tmp_path / "o"), "--orthophotos", str(tmp_path), "--test-frames", "450", "--frames", "20"]))
    assert seen["real"].frames_dev == 450 and seen["real"].frames_train == 20
    with pytest.raises(ConfigError, match="--test-frames"):
        cli.run(p.parse_args([str(tmp_path / "p"), "--orthophotos", str(tmp_path), "--test-frames", "1"]))
    with pytest.raises(ConfigError, match="--world-size"):
        cli.run(p.parse_args([str(tmp_path / "q"), "--orthophotos", str(tmp_path), "--world-size", "100"]))
