"""bevloc.synth: world pieces, sensor models, splits, and the small preset end to end."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bevloc import _core
from bevloc.errors import ConfigError
from bevloc.synth import preset
from bevloc.synth.config import CameraConfig, DriveConfig, GpsConfig, OdometryConfig, SynthConfig, WorldConfig
from bevloc.synth.sensors import S21_NATIVE, T_base_cam, gps_fixes, noisy_depth, odometry, s21_intrinsics
from bevloc.synth.shadows import cast_shadow, sun_vector
from bevloc.synth.splits import overlap_fraction, plan_trajectories
from bevloc.synth.terrain import sample_bilinear
from bevloc.synth.landcover import shared_data_dir
from bevloc.synth.trails import make_trails, trail_distance
from bevloc.synth.trajectory import Trajectory, drive, plan_route
from bevloc.types import wrap_angle

needs_renderer = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="bevloc._core.Scene (synth-render) not built")


def _straight(n: int = 501, v: float = 2.0, yaw: float = 0.3, rate: float = 50.0) -> Trajectory:
    t = np.arange(n) / rate
    xy = np.stack([v * t * np.cos(yaw), v * t * np.sin(yaw)], 1) + 10.0
    z = np.zeros(n)
    return Trajectory(t, xy, z, np.full(n, yaw), z, z, np.full(n, v))


# ---------------------------------------------------------------- config
def test_presets_and_validation():
    assert preset("standard").splits.train == 15 and preset("standard").splits.test == 3
    assert preset("small").world.size < preset("standard").world.size
    with pytest.raises(ConfigError, match="unknown synth preset 'big'"):
        preset("big")
    with pytest.raises(ConfigError, match="gap.strength"):
        replace(SynthConfig(), gap=replace(SynthConfig().gap, strength=1.5))
    with pytest.raises(ConfigError, match="world.size"):
        SynthConfig(world=WorldConfig(size=10.0))
    held = SynthConfig().heldout()
    assert held.seed != SynthConfig().seed and held.world.naip_year != SynthConfig().world.naip_year
    assert held.world.crs_origin[0] == SynthConfig().world.crs_origin[0] + 5000.0


# ---------------------------------------------------------------- sensors
def test_s21_intrinsics_scaling():
    w0, h0, fx, fy, cx, cy, _ = S21_NATIVE
    np.testing.assert_allclose(s21_intrinsics(w0, h0), [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    K = s21_intrinsics(512, 384)
    # a ray through native pixel (u, v) lands at the scaled position of that pixel's centre
    u, v = 800.0, 100.0
    ray = np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
    p = K @ ray
    np.testing.assert_allclose(p[:2] / p[2], [(u + 0.5) * 512 / w0 - 0.5, (v + 0.5) * 384 / h0 - 0.5])


@settings(max_examples=40, deadline=None)
@given(w=st.integers(16, 4096), h=st.integers(16, 4096), u=st.floats(-0.5, 1023.5), v=st.floats(-0.5, 543.5))
def test_s21_intrinsics_scaling_property(w, h, u, v):
    """Resizing maps the native pixel (u, v) to ((u + 0.5) sx - 0.5, (v + 0.5) sy - 0.5)."""
    _, _, fx, fy, cx, cy, _ = S21_NATIVE
    p = s21_intrinsics(w, h) @ np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
    np.testing.assert_allclose(p[:2], [(u + 0.5) * w / 1024 - 0.5, (v + 0.5) * h / 544 - 0.5], rtol=1e-9, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=30),
       st.floats(0.1, 20.0))
def test_overlap_fraction_property(points, radius):
    """Matches a brute-force count, and a set always fully overlaps itself."""
    a = np.asarray(points)
    b = a[::-1] + 3.0
    brute = np.mean([np.min(np.hypot(*(b - p).T)) <= radius for p in a])
    assert overlap_fraction(a, b, radius) == pytest.approx(brute)
    assert overlap_fraction(a, a, radius) == 1.0


def test_T_base_cam_is_a_forward_camera():
    T = T_base_cam(CameraConfig(pitch_deg=0.0, mount_xyz=(0.5, 0.0, 1.5)))
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)  # optical z = base forward
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)  # optical x = base right
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # optical y = base down
    tilted = T_base_cam(CameraConfig(pitch_deg=10.0))[:3, 2]
    assert tilted[2] == pytest.approx(-np.sin(np.deg2rad(10.0)))  # looks down


def test_depth_noise_grows_with_range_squared():
    rng = np.random.default_rng(0)
    K = s21_intrinsics(512, 384)
    cfg = CameraConfig(dropout_fraction=0.0)
    stds = {}
    for z in (5.0, 20.0):
        d = noisy_depth(rng, np.full((384, 512), z, np.float32), K, cfg)
        stds[z] = float(np.nanstd(d))
        fb = S21_NATIVE[6] * K[0, 0] / S21_NATIVE[2]
        sigma_d = cfg.disparity_noise_px * K[0, 0] / S21_NATIVE[2]
        expected = z * z * sigma_d / fb * np.hypot(0.7, 0.7)
        assert stds[z] == pytest.approx(expected, rel=0.35)
    assert 10.0 < stds[20.0] / stds[5.0] < 24.0  # ~16 = (20 / 5)^2
    raw = np.full((384, 512), 10.0, np.float32)
    raw[:10] = np.inf
    raw[10:20] = 1.0
    raw[20:30] = 60.0
    d = noisy_depth(rng, raw, K, CameraConfig(dropout_fraction=0.05))
    assert np.isnan(d[:30]).all()
    body = d[30:]
    assert 0.03 < np.isnan(body).mean() < 0.08
    assert np.nanmin(d) >= 2.5 and np.nanmax(d) <= 40.0


def test_odometry_drift_model():
    tr = _straight()
    exact = OdometryConfig(scale_std=0.0, yaw_rate_bias_std_deg=0.0, yaw_rate_bias_walk_deg=0.0,
                           yaw_noise_deg=0.0, distance_noise=0.0, enu_aligned=False)
    od = odometry(np.random.default_rng(0), tr, exact)
    np.testing.assert_allclose(od[0], 0.0)
    np.testing.assert_allclose(od[-1, :2], [np.hypot(*(tr.xy[-1] - tr.xy[0])), 0.0], atol=1e-9)
    biased = replace(exact, scale_std=0.05, yaw_rate_bias_std_deg=1.0)
    od = odometry(np.random.default_rng(3), tr, biased)
    length = np.hypot(*(tr.xy[-1] - tr.xy[0]))
    draws = np.random.default_rng(3)  # the model draws the scale error, then the yaw-rate bias
    s = draws.normal(0.0, 0.05)
    b = np.deg2rad(draws.normal(0.0, 1.0))
    assert np.sum(np.hypot(*np.diff(od[:, :2], axis=0).T)) == pytest.approx(length * (1 + s), rel=1e-9)
    assert od[-1, 2] == pytest.approx(b * tr.t[-1], rel=1e-6)


def test_enu_aligned_odometry_starts_at_the_true_heading():
    tr = _straight()
    exact = OdometryConfig(scale_std=0.0, yaw_rate_bias_std_deg=0.0, yaw_rate_bias_walk_deg=0.0,
                           yaw_noise_deg=0.0, distance_noise=0.0, enu_aligned=True, heading_error_deg=0.0)
    od = odometry(np.random.default_rng(0), tr, exact)
    assert od[0, 2] == pytest.approx(wrap_angle(tr.yaw[0]), abs=1e-12)
    # with no drift the odometry track is the true track, translated to the origin
    np.testing.assert_allclose(od[:, :2], tr.xy - tr.xy[0], atol=1e-9)
    noisy = replace(exact, heading_error_deg=2.0)
    errs = [wrap_angle(odometry(np.random.default_rng(k), tr, noisy)[0, 2] - tr.yaw[0]) for k in range(200)]
    assert np.std(errs) == pytest.approx(np.deg2rad(2.0), rel=0.2)


def test_gps_rate_noise_and_outages():
    from pyproj import Transformer

    tr = _straight(n=3001)  # 60 s
    cfg = GpsConfig(outages_per_minute=0.0)
    g = gps_fixes(np.random.default_rng(1), tr, cfg, "EPSG:32617", (585000.0, 4476000.0), 50.0)
    assert np.allclose(np.diff(g["t"]), 1 / 50.0)
    e, n = Transformer.from_crs("EPSG:4326", "EPSG:32617", always_xy=True).transform(g["lon"], g["lat"])
    truth = np.stack([np.interp(g["t"], tr.t, tr.xy[:, k]) for k in range(2)], 1) + [585000.0, 4476000.0]
    err = np.hypot(e - truth[:, 0], n - truth[:, 1])
    assert 0.2 < np.sqrt(np.mean(err**2)) < 5.0  # metre-level
    g = gps_fixes(np.random.default_rng(1), tr, replace(cfg, outages_per_minute=3.0), "EPSG:32617", (585000.0, 4476000.0), 50.0)
    assert len(g["outages"]) > 0
    for a, b in g["outages"]:
        assert not np.any((g["t"] >= a) & (g["t"] < b))


# ---------------------------------------------------------------- world pieces
def test_tum_ground_truth_round_trip(tmp_path: Path):
    from bevloc.synth.export import write_ground_truth
    from bevloc.synth.trajectory import rotation_zyx
    from bevloc.trajectory import read_tum

    rng = np.random.default_rng(0)
    n = 50
    yaw, pitch, roll = rng.uniform(-3, 3, n), rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = rotation_zyx(yaw, pitch, roll)
    T[:, :3, 3] = rng.uniform(0, 500, (n, 3))
    stamps = 1.69e9 + np.arange(n) * 0.1
    write_ground_truth(tmp_path / "a.gt.tum", stamps, T, (585000.0, 4476000.0))
    st, pose = np.split(read_tum(tmp_path / "a.gt.tum"), [1], axis=1)  # (N, 1) stamps, (N, 3) poses
    np.testing.assert_allclose(st[:, 0], stamps, atol=1e-6)
    np.testing.assert_allclose(pose[:, :2], T[:, :2, 3] + [585000.0, 4476000.0], atol=1e-4)
    np.testing.assert_allclose(np.angle(np.exp(1j * (pose[:, 2] - yaw))), 0.0, atol=1e-6)
    R = rotation_zyx(yaw[:1], pitch[:1], roll[:1])[0]
    assert np.allclose(R @ R.T, np.eye(3)) and R[2, 0] == pytest.approx(-np.sin(pitch[0]))


def test_trails_connected_and_rasterised():
    rng = np.random.default_rng(0)
    net = make_trails(rng, 600.0, 45.0, 2.6, 5.0)
    for e, (a, b) in enumerate(net.edges):
        np.testing.assert_allclose(net.polylines[e][0], net.nodes[a])
        np.testing.assert_allclose(net.polylines[e][-1], net.nodes[b])
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(net.edges)), tuple(net.edges.T)), shape=(len(net.nodes),) * 2)
    assert connected_components(g, directed=False)[0] == 1
    assert (net.kind == 1).any()
    dist, kind = trail_distance(net, 600.0, 0.5)
    pts = np.concatenate(net.polylines)
    assert np.all(sample_bilinear(dist, 0.5, pts) < 0.5)
    assert dist.max() > 20.0 and set(np.unique(kind)) <= {-1, 0, 1}


def test_trajectory_dynamics_and_determinism():
    net = make_trails(np.random.default_rng(2), 800.0, 45.0, 2.6, 5.0)
    flat = np.zeros((400, 400), np.float32)
    cfg = DriveConfig()
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        route = plan_route(rng, net, 400.0)
        runs.append(drive(rng, route, cfg, 60.0, flat, 2.0))
    tr = runs[0]
    np.testing.assert_array_equal(tr.xy, runs[1].xy)
    assert len(tr) == 3001 and np.allclose(np.diff(tr.t), 0.02)
    assert tr.speed.max() <= cfg.speed_max + 1e-9 and tr.speed.min() >= 0.5 * cfg.speed_min - 1e-9
    acc = np.diff(tr.speed) / np.diff(tr.t)
    assert np.abs(acc).max() < 1.5 * cfg.accel
    v = np.hypot(*np.diff(tr.xy, axis=0).T) / 0.02
    np.testing.assert_allclose(v, 0.5 * (tr.speed[1:] + tr.speed[:-1]), rtol=0.05, atol=0.05)
    # the robot stays on (near) the trail it follows
    dist, _ = trail_distance(net, 800.0, 0.5)
    assert np.percentile(sample_bilinear(dist, 0.5, tr.xy), 95) < 2.0


def test_cast_shadow_of_a_box_matches_geometry():
    size, res = 100.0, 0.5
    box = np.array([[2, 50.0, 50.0, 0.0, 2.0, 2.0, 10.0, 0.5, 0.5, 0.5, 0.0, 0.0]], np.float32)
    sun = sun_vector(90.0, 45.0)  # sun in the east, 45 deg up: a 10 m shadow to the west
    sh = cast_shadow(box, size, res, sun)
    row = int(round(size / res - 50.0 / res - 0.5))
    xs = (np.arange(sh.shape[1]) + 0.5) * res
    dark = xs[sh[row] < 0.5]
    assert dark.min() == pytest.approx(48.0 - 10.0, abs=1.0) and dark.max() <= 52.5
    assert sh[row, xs > 53.0].min() == 1.0  # nothing on the sun's side
    assert sh[:, :].mean() > 0.9


def test_domain_gap_strength():
    from bevloc.synth.world import build_world

    cfg = preset("small")
    same = build_world(replace(cfg, gap=replace(cfg.gap, strength=0.0)))
    np.testing.assert_array_equal(same.ground.albedo, same.map_day.albedo)
    np.testing.assert_array_equal(same.ground.objects, same.map_day.objects)
    np.testing.assert_allclose(same.ground.sun, same.map_day.sun)
    full = build_world(cfg)
    assert len(full.map_day.objects) < len(full.ground.objects)  # some trees gone
    diff = np.abs(full.ground.albedo.astype(int) - full.map_day.albedo.astype(int)).mean()
    assert diff > 5.0 and np.degrees(np.arccos(np.clip(full.ground.sun @ full.map_day.sun, -1, 1))) > 20


@pytest.mark.skipif(not (shared_data_dir() / "elevation" / "hag.tif").is_file(), reason="shared elevation data absent")
def test_tree_statistics_from_real_canopy():
    from bevloc.synth.objects import tree_statistics

    s = tree_statistics()
    assert s.source == "hag.tif" and len(s.heights) > 100
    assert 5.0 < np.median(s.heights) < 25.0  # the README: crowns 5-25 m
    assert np.all(s.radii <= 0.45 * s.heights + 1e-9) and np.median(s.radii) > 1.5
    assert 3.0 < s.spacing < 40.0


def test_splits_overlap_below_five_percent():
    cfg = preset("standard")
    net = make_trails(np.random.default_rng(cfg.seed), 1000.0, cfg.world.trail_nodes_per_km2, 2.6, 5.0)
    flat = np.zeros((500, 500), np.float32)
    plans = plan_trajectories(cfg, net, flat, {"train": 15, "val": 2, "test": 3}, seed=0)
    assert [p.split for p in plans].count("train") == 15
    xy = {s: np.concatenate([p.traj.xy for p in plans if p.split == s]) for s in ("train", "val", "test")}
    assert overlap_fraction(xy["test"], xy["train"], 5.0) < 0.05
    assert overlap_fraction(xy["train"], xy["train"], 5.0) == 1.0


# ---------------------------------------------------------------- end to end (needs the renderer)
def _tiny():
    """The small preset with a 160 x 120 camera and 20 frames (fast tests)."""
    cfg = preset("small")
    return replace(cfg, camera=replace(cfg.camera, width=160, height=120), splits=replace(cfg.splits, frames=20, val=0, test=0))


@pytest.fixture(scope="module")
def small_world(tmp_path_factory) -> Path:
    if not hasattr(_core, "Scene"):
        pytest.skip("bevloc._core.Scene (synth-render) not built")
    from bevloc.synth.pipeline import generate

    out = tmp_path_factory.mktemp("synth") / "small"
    generate(_tiny(), out, progress=False)
    return out


@needs_renderer
def test_small_world_files_and_bag_contents(small_world: Path):
    from rosbags.highlevel import AnyReader

    from bevloc.io import BagReader, TopicConfig
    from bevloc.maps import load_map
    from bevloc.synth.export import CAMERA_FRAME

    doc = json.loads((small_world / "splits.json").read_text())
    (name,) = doc["world"]["train"]
    bag = small_world / doc["world"]["trajectories"][name]["bag"]
    for f in ("map.tif", "map.yaml", "map.png", f"{name}.gt.tum"):
        assert (small_world / f).is_file(), f
    with AnyReader([bag]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
    top = TopicConfig()
    assert types[top.image] == "sensor_msgs/msg/CompressedImage"
    assert types[top.depth] == "sensor_msgs/msg/Image" and types[top.gps] == "sensor_msgs/msg/NavSatFix"
    cfg = _tiny()
    K = s21_intrinsics(cfg.camera.width, cfg.camera.height)
    stamps, gt = np.loadtxt(small_world / f"{name}.gt.tum")[:, 0], np.loadtxt(small_world / f"{name}.gt.tum")
    with BagReader(bag) as r:
        frames = list(r)
    assert len(frames) == 20
    np.testing.assert_allclose([f.stamp for f in frames], stamps, atol=1e-6)
    np.testing.assert_allclose(frames[0].K, K, rtol=1e-9)
    np.testing.assert_allclose(frames[0].T_base_cam, T_base_cam(cfg.camera), atol=1e-9)
    f = frames[5]
    assert f.rgb.shape == (cfg.camera.height, cfg.camera.width, 3) and f.rgb.dtype == np.uint8
    valid = np.isfinite(f.depth)
    assert valid.mean() > 0.2 and np.nanmin(f.depth) >= 2.5 - 1e-3 and np.nanmax(f.depth) <= 40.0 + 1e-3
    assert f.gps is not None and f.odom is not None
    amap = load_map(small_world / "map.tif")
    assert amap.contains(gt[:, 1:3]).all()
    assert amap.resolution == pytest.approx(cfg.gap.map_resolution)
    lat, lon = amap.world_to_latlon(gt[:1, 1:3])
    assert abs(f.gps.latitude - lat[0]) < 1e-3 and abs(f.gps.longitude - lon[0]) < 1e-3
    assert CAMERA_FRAME.endswith("optical_frame")


@needs_renderer
def test_generation_is_deterministic(small_world: Path, tmp_path: Path):
    from bevloc.synth.pipeline import generate

    generate(_tiny(), tmp_path, progress=False)
    for f in ("train_00.gt.tum", "map.png"):
        assert (tmp_path / f).read_bytes() == (small_world / f).read_bytes(), f
    from bevloc.io import BagReader

    with BagReader(small_world / "train_00.bag") as a, BagReader(tmp_path / "train_00.bag") as b:
        for fa, fb in zip(a, b):
            np.testing.assert_array_equal(fa.rgb, fb.rgb)
            np.testing.assert_array_equal(fa.depth, fb.depth)


@needs_renderer
def test_ros2_bags_with_imu(tmp_path: Path):
    from rosbags.highlevel import AnyReader

    from bevloc.io import BagReader, TopicConfig
    from bevloc.synth.pipeline import generate

    cfg = _tiny()
    cfg = replace(cfg, ros2=True, gps=replace(cfg.gps, imu=True), splits=replace(cfg.splits, frames=5))
    generate(cfg, tmp_path, progress=False)
    bag = tmp_path / "train_00"
    assert bag.is_dir() and any(p.suffix == ".mcap" for p in bag.iterdir())
    with AnyReader([bag]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    top = TopicConfig()
    assert counts[top.image] == 5 and counts[top.imu] >= 40  # 100 Hz over 0.4 s
    with BagReader(bag) as r:
        frames = list(r)
    assert len(frames) == 5 and frames[0].rgb.shape == (120, 160, 3)


def test_cli_maps_options_to_the_config(tmp_path: Path, capsys, monkeypatch):
    import argparse

    import bevloc.synth.pipeline as pipeline
    from bevloc.synth import cli

    seen = {}

    def fake_generate(cfg, out_dir, progress=True):  # records the config; the pipeline is tested above
        seen["cfg"], seen["progress"] = cfg, progress
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)  # the CLI made OUT_DIR before generating
        doc = {"generation_s": 1.0, "disk_bytes": 10, "world": {"trajectories": {"train_00": {}}, "overlap": {}}}
        (out / "splits.json").write_text(json.dumps(doc))
        return out / "splits.json"

    monkeypatch.setattr(pipeline, "generate", fake_generate)
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args([str(tmp_path / "o"), "--preset", "standard", "--seed", "3", "--world-size", "600",
                         "--frames", "50", "--trajectories", "4", "--ros2", "--no-progress"])
    assert cli.run(args) == 0
    cfg = seen["cfg"]
    assert cfg.seed == 3 and cfg.ros2 and cfg.world.size == 600.0 and not seen["progress"]
    assert cfg.splits.frames == 50 and cfg.splits.train == 4 and cfg.splits.test == 3
    assert "wrote 1 trajectories" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        p.parse_args([str(tmp_path), "--preset", "huge"])
