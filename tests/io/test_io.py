"""bevloc.io: bags written with BagWriter read back exactly (all backends and encodings)."""

from __future__ import annotations

import argparse
import logging
import math

import cv2
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from _io_bags import BACKENDS, D, H, K, T0, T_BASE_CAM, W, bag_path, smooth_rgb, write_standard
from bevloc.errors import (
    BagError,
    ConfigError,
    DtypeError,
    EncodingError,
    InvalidValueError,
    ShapeError,
    TopicNotFoundError,
    TransformNotFoundError,
)
from bevloc.io import BagReader, BagWriter, TfTree, TopicConfig, bag_summary, read_gps, read_odometry
from bevloc.io.tracks import OdometryTrack
from bevloc.types import wrap_angle


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _assert_se2_close(actual: np.ndarray, expect: np.ndarray, atol: float) -> None:
    np.testing.assert_allclose(actual[:2], expect[:2], atol=atol)
    assert abs(_wrap(float(actual[2]) - float(expect[2]))) < atol, (actual, expect)


def _odom_formula(ts: list[float], poses: list[np.ndarray], t: float) -> np.ndarray:
    """Plain SE(2) interpolation: translation linear, yaw along the shortest arc."""
    i = int(np.searchsorted(ts, t))
    if i < len(ts) and ts[i] == t:
        return poses[i]
    t0, t1, p0, p1 = ts[i - 1], ts[i], poses[i - 1], poses[i]
    a = (t - t0) / (t1 - t0)
    return np.array([p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), _wrap(p0[2] + a * _wrap(p1[2] - p0[2]))])


# ---------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("backend", list(BACKENDS))
def test_roundtrip_exact(tmp_path, backend):
    truth = write_standard(bag_path(tmp_path, backend), n=6, writer_kw=BACKENDS[backend])
    with BagReader(truth.path) as reader:
        frames = list(reader)
        assert reader.stats.frames == 6 and reader.stats.dropped_no_depth == 0
        np.testing.assert_array_equal(reader.camera.D, D) if not reader.camera.from_projection else None
    assert [f.stamp for f in frames] == truth.stamps
    assert [f.depth_stamp for f in frames] == truth.depth_stamps
    assert [f.index for f in frames] == list(range(6))
    for f, rgb, depth in zip(frames, truth.rgb, truth.depth):
        assert f.rgb.dtype == np.uint8 and f.rgb.shape == (H, W, 3)
        np.testing.assert_array_equal(f.rgb, rgb)
        assert f.depth.dtype == np.float32
        np.testing.assert_array_equal(f.depth, depth)  # NaN in the same places, values bit-exact
        np.testing.assert_array_equal(f.K, K)
        np.testing.assert_allclose(f.T_base_cam, T_BASE_CAM, atol=1e-12)
        expect = _odom_formula(truth.odom_stamps, truth.odom, f.stamp)
        _assert_se2_close(f.odom, expect, 1e-9)
        assert f.gps is not None and f.odom_pose.shape == (4, 4) and f.odom_covariance.shape == (3, 3)


@pytest.mark.parametrize("backend", ["ros1", "ros2-mcap"])
def test_camera_info_spellings_and_projection(tmp_path, backend):
    truth = write_standard(bag_path(tmp_path, backend), n=2, writer_kw=BACKENDS[backend])
    with BagReader(truth.path, use_projection=False) as r:
        np.testing.assert_array_equal(r.camera.K, K)
        np.testing.assert_array_equal(r.camera.D, D)
        assert (r.camera.width, r.camera.height, r.camera.frame_id) == (W, H, "cam_optical")
    with BagReader(truth.path, use_projection=True) as r:  # P = [K | 0] written by default
        np.testing.assert_array_equal(r.camera.K, K)
        assert not r.camera.D.any() and r.camera.from_projection


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"])
def test_color_encodings(tmp_path, encoding):
    truth = write_standard(tmp_path / "c.bag", n=3, color=encoding)
    frames = list(BagReader(truth.path))
    for f, rgb in zip(frames, truth.rgb):
        expect = np.repeat(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[..., None], 3, 2) if encoding == "mono8" else rgb
        np.testing.assert_array_equal(f.rgb, expect)


def test_compressed_colour(tmp_path):
    png = list(BagReader(write_standard(tmp_path / "p.bag", n=3, color="png").path))
    jpg_truth = write_standard(tmp_path / "j.bag", n=3, color="jpeg")
    jpg = list(BagReader(jpg_truth.path))
    for f, rgb in zip(png, write_standard(tmp_path / "p2.bag", n=3).rgb):
        np.testing.assert_array_equal(f.rgb, rgb)  # PNG is lossless; same seed -> same images
    for f, rgb in zip(jpg, jpg_truth.rgb):  # exactly OpenCV's JPEG round trip, in RGB order
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
        np.testing.assert_array_equal(f.rgb, cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
        assert np.abs(f.rgb.astype(int) - rgb.astype(int)).mean() < 8.0


@pytest.mark.parametrize("ros2", [False, True])
def test_depth_16uc1_and_compressed(tmp_path, ros2):
    kw = dict(ros2=True) if ros2 else {}
    for enc, comp in [("16UC1", False), ("16UC1", True), ("32FC1", True)]:
        name = f"d_{enc}_{comp}" + ("" if ros2 else ".bag")
        truth = write_standard(tmp_path / name, n=2, writer_kw=kw, depth_encoding=enc, depth_compressed=comp)
        for f, d in zip(BagReader(truth.path), truth.depth):
            nan = np.isnan(d)
            np.testing.assert_array_equal(np.isnan(f.depth), nan)
            if enc == "16UC1":  # millimetres: exact to the rounding of the mm
                np.testing.assert_array_equal(f.depth[~nan], np.rint(d[~nan].astype(np.float64) * 1000).astype(np.float32) * np.float32(1e-3))
            else:  # image_transport inverse-depth quantisation (A = 100 * 101): |dd| <= d^2 / 2A
                err = np.abs(f.depth[~nan] - d[~nan])
                assert np.all(err <= d[~nan] ** 2 / (2 * 100 * 101) * 1.02 + 1e-5), err.max()


def test_step_padding_and_endianness(tmp_path):
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    step = 3 * W + 7
    padded = np.zeros((H, step), np.uint8)
    padded[:, : 3 * W] = rgb.reshape(H, -1)
    padded[:, 3 * W :] = 0xAB
    depth_m = rng.uniform(1, 5, (H, W)).astype(np.float32)
    mm_be = np.rint(depth_m * 1000).astype(">u2")
    path = tmp_path / "pad.bag"
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_camera_info("/cam/camera_info", T0, K, W, H, "cam")
        w.write_image_raw("/cam/image", T0, padded.tobytes(), H, W, "rgb8", step, "cam")
        w.write_image_raw("/cam/depth", T0, mm_be.tobytes(), H, W, "16UC1", 2 * W, "cam", is_bigendian=True)
        w.write_image_raw("/cam/depth32", T0, depth_m.astype(">f4").tobytes(), H, W, "32FC1", 4 * W, "cam", is_bigendian=True)
    f = next(iter(BagReader(path, topics=TopicConfig(image="/cam/image", depth="/cam/depth"))))
    np.testing.assert_array_equal(f.rgb, rgb)
    np.testing.assert_array_equal(f.depth, mm_be.astype(np.float32) * np.float32(1e-3))
    cfg = TopicConfig(image="/cam/image", depth="/cam/depth32")
    np.testing.assert_array_equal(next(iter(BagReader(path, topics=cfg))).depth, depth_m)


def test_unknown_encoding_raises(tmp_path):
    path = tmp_path / "enc.bag"
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_camera_info("/cam/camera_info", T0, K, W, H, "cam")
        w.write_image_raw("/cam/image", T0, bytes(2 * W * H), H, W, "yuv422", 2 * W, "cam")
        w.write_depth("/cam/depth", T0, np.ones((H, W), np.float32), "cam")
    with pytest.raises(EncodingError, match=r"yuv422.*") as e:
        list(BagReader(path))
    assert "/cam/image" in str(e.value)


# ---------------------------------------------------------------------------- sync and interpolation
def test_sync_tolerance_and_drops(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "sync.bag"
    offsets = [0.0, 0.015, -0.019, 0.03, None, -0.05, 0.005, 0.021]  # None: no depth at all
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        for i, off in enumerate(offsets):
            t = T0 + 0.1 * i
            w.write_camera_info("/cam/camera_info", t, K, W, H, "cam")
            w.write_image("/cam/image", t, smooth_rgb(rng), "cam", compressed=False)
            if off is not None:
                w.write_depth("/cam/depth", t + off, np.full((H, W), 1.0 + i, np.float32), "cam", encoding="32FC1")
            if i == 6:  # a second, farther candidate for frame 6
                w.write_depth("/cam/depth", t + 0.012, np.full((H, W), 99.0, np.float32), "cam", encoding="32FC1")
    r = BagReader(path, sync_tolerance=0.02)
    frames = list(r)
    assert [round(f.stamp - T0, 3) for f in frames] == [0.0, 0.1, 0.2, 0.6]
    assert [float(f.depth[0, 0]) for f in frames] == [1.0, 2.0, 3.0, 7.0]  # nearest candidate wins
    assert r.stats.dropped_no_depth == 4 and r.stats.color_images == 8 and r.stats.frames == 4
    assert all(f.odom is None for f in frames) and r.stats.no_odometry == 4  # no odometry topic
    wide = list(BagReader(path, sync_tolerance=0.06))
    assert len(wide) == 8 and float(wide[4].depth[0, 0]) == 6.0  # frame 4 borrows frame 5's depth, 50 ms off


def test_odometry_interpolation_gaps_and_span(tmp_path):
    ts = [T0 + x for x in (0.0, 0.1, 0.2, 1.5, 1.6)]  # a 1.3 s gap
    poses = [np.array(p) for p in ([0, 0, 3.0], [1, 0.5, -3.0], [2, 1, -2.5], [3, 3, 0.0], [4, 3, 0.1])]
    track = OdometryTrack(
        np.array(ts), np.stack(poses), np.zeros((5, 4, 4)), np.zeros((5, 4)), np.stack([np.eye(3) * (i + 1) for i in range(5)])
    )
    from bevloc.io import tracks  # build the full track through the message path as well
    from bevloc.io._se3 import matrix_to_quat, se2_to_matrix

    T = np.stack([se2_to_matrix(*p) for p in poses])
    track = OdometryTrack(track.stamps, track.xyyaw, T, np.stack([matrix_to_quat(M[:3, :3]) for M in T]), track.covariance)
    for t in (T0 + 0.05, T0 + 0.13, T0 + 0.2, T0 + 1.55):
        xy, pose, cov = track.interpolate(t, max_gap=0.5, tolerance=0.02)
        _assert_se2_close(xy, _odom_formula(ts, poses, t), 1e-12)
        np.testing.assert_allclose(pose[:2, 3], xy[:2], atol=1e-12)  # planar: SE(3) agrees with SE(2)
        assert abs(_wrap(math.atan2(pose[1, 0], pose[0, 0]) - xy[2])) < 1e-9
    # crossing +-pi goes the short way (3.0 -> -3.0 is +0.28 rad, not -6 rad)
    mid = track.interpolate(T0 + 0.05, 0.5, 0.02)[0][2]
    assert abs(_wrap(mid - (3.0 + 0.5 * (2 * math.pi - 6.0)))) < 1e-12
    assert track.interpolate(T0 + 0.8, max_gap=0.5, tolerance=0.02) is None  # inside the gap
    assert track.interpolate(T0 - 0.01, 0.5, 0.02) is not None  # within tolerance of the start
    assert track.interpolate(T0 - 0.05, 0.5, 0.02) is None and track.interpolate(T0 + 1.7, 0.5, 0.02) is None
    assert tracks.slerp is not None


@settings(max_examples=60, deadline=None)
@given(y0=st.floats(-math.pi, math.pi), dy=st.floats(-3.1, 3.1), a=st.floats(0.0, 1.0))
@example(y0=-math.pi, dy=0.0, a=0.0)  # once flaky: the exact hit returned the stored -pi unwrapped
@example(y0=math.pi, dy=0.0, a=0.0)
@example(y0=-math.pi, dy=0.0, a=0.5)
@example(y0=3.0, dy=0.5, a=1.0)
def test_se2_yaw_interpolation_property(y0, dy, a):
    """The interpolated yaw lies on the shortest arc, a fraction ``a`` of the way."""
    from bevloc.io._se3 import matrix_to_quat, se2_to_matrix

    poses = [np.array([0.0, 0.0, y0]), np.array([1.0, 2.0, _wrap(y0 + dy)])]
    T = np.stack([se2_to_matrix(*p) for p in poses])
    track = OdometryTrack(np.array([0.0, 1.0]), np.stack(poses), T, np.stack([matrix_to_quat(M[:3, :3]) for M in T]), np.zeros((2, 3, 3)))
    xy, pose, _ = track.interpolate(a, 2.0, 0.0)
    assert abs(_wrap(xy[2] - (y0 + a * dy))) < 1e-9
    assert abs(_wrap(math.atan2(pose[1, 0], pose[0, 0]) - (y0 + a * dy))) < 1e-7  # slerp agrees
    np.testing.assert_allclose(xy[:2], [a, 2 * a], atol=1e-12)
    assert -math.pi < xy[2] <= math.pi and float(wrap_angle(xy[2])) == xy[2]  # (-pi, pi], rust/src/lib.rs


def test_yaw_of_a_rotation_due_west_is_plus_pi():
    """atan2 gives -pi for a heading due west with a tiny negative sine; bevloc reports (-pi, pi]."""
    from bevloc.io._se3 import se2_to_matrix, yaw_of
    from bevloc.vo import se2_from_se3

    for yaw in (-math.pi, math.pi):
        T = se2_to_matrix(1.0, 2.0, yaw)
        assert yaw_of(T[:3, :3]) == math.pi and se2_from_se3(T)[2] == math.pi


def test_slerp_3d_midpoint():
    from bevloc.io._se3 import matrix_to_quat, quat_to_matrix
    from bevloc.io.tracks import slerp

    rng = np.random.default_rng(5)
    for _ in range(20):
        q0, q1 = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
        m = quat_to_matrix(slerp(q0, q1, 0.5))
        R0, R1 = quat_to_matrix(q0), quat_to_matrix(q1)
        np.testing.assert_allclose(R0.T @ m, m.T @ R1, atol=1e-9)  # two equal half-steps
        np.testing.assert_allclose(quat_to_matrix(slerp(q0, q1, 0.0)), R0, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(R1)), R1, atol=1e-12)


def test_gps_interpolation_and_outage(tmp_path):
    path = tmp_path / "gps.bag"
    fixes = [(0.0, 40.0, -80.0, 0), (1.0, 40.001, -80.002, 0), (2.0, 40.002, -80.004, -1), (5.0, 40.005, -80.01, 1)]
    with BagWriter(path) as w:
        for t, la, lo, s in fixes:
            w.write_navsat("/fix", T0 + t, la, lo, 100.0 + t, np.eye(3) * (1 + t), status=s)
    g = read_gps(path)
    np.testing.assert_array_equal(g.status, [0, 0, -1, 1])
    f = g.at(T0 + 0.25, max_gap=1.5, window=0.25)
    assert f.latitude == pytest.approx(40.00025, abs=1e-12) and f.longitude == pytest.approx(-80.0005, abs=1e-12)
    assert f.altitude == pytest.approx(100.25) and f.stamp == T0 + 0.25
    np.testing.assert_allclose(f.position_covariance, np.eye(3) * 1.25)
    near = g.at(T0 + 1.2, max_gap=1.5, window=0.25)  # next valid fix is 4 s later: nearest fix
    assert near.stamp == T0 + 1.0 and near.latitude == 40.001
    assert g.at(T0 + 2.0, 1.5, 0.25) is None  # the NO_FIX sample is ignored; outage
    assert g.at(T0 + 4.9, 1.5, 0.25).status == 1


def test_read_odometry_and_summary(tmp_path):
    truth = write_standard(tmp_path / "s.bag", n=4)
    od = read_odometry(truth.path)
    np.testing.assert_array_equal(od.stamps, truth.odom_stamps)
    np.testing.assert_allclose(od.xyyaw, np.stack(truth.odom), atol=1e-12)
    np.testing.assert_allclose(od.covariance[3], np.diag([0.01, 0.02, 0.06]) * 4)
    assert od.frame_id == "odom" and od.child_frame_id == "base_link"
    s = bag_summary(truth.path)
    assert s.kind == "ros1" and s.topics["/cam/image"] == ("sensor_msgs/msg/Image", 4)
    assert s.start == truth.odom_stamps[0] and s.end == pytest.approx(truth.depth_stamps[-1])
    assert s.damage is None and s.message_count == sum(c for _, c in s.topics.values())


# ---------------------------------------------------------------------------- tf
def test_tf_chain_both_directions():
    tree = TfTree()
    tree.add("base_link", "mount", _io_T("mount"))
    tree.add("cam_link", "mount", np.linalg.inv(_io_T("link")))  # edge stored child -> parent
    tree.add("/cam_link", "cam_optical", _io_T("optical"))
    np.testing.assert_allclose(tree.lookup("base_link", "cam_optical"), T_BASE_CAM, atol=1e-12)
    np.testing.assert_allclose(tree.lookup("cam_optical", "base_link"), np.linalg.inv(T_BASE_CAM), atol=1e-12)
    with pytest.raises(TransformNotFoundError, match="lidar"):
        tree.lookup("base_link", "lidar")


def _io_T(which: str) -> np.ndarray:
    from _io_bags import T_BASE_MOUNT, T_LINK_OPTICAL, T_MOUNT_LINK

    return {"mount": T_BASE_MOUNT, "link": T_MOUNT_LINK, "optical": T_LINK_OPTICAL}[which]


def test_extrinsics_override_and_missing_tf(tmp_path):
    truth = write_standard(tmp_path / "notf.bag", n=2, tf=False)
    with pytest.raises(TransformNotFoundError, match="T_base_cam"):
        BagReader(truth.path)
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    f = next(iter(BagReader(truth.path, T_base_cam=T)))
    np.testing.assert_array_equal(f.T_base_cam, T)
    with pytest.raises(ShapeError, match="T_base_cam"):
        BagReader(truth.path, T_base_cam=np.eye(3))
    with pytest.raises(TransformNotFoundError, match="base_frame|frames"):
        BagReader(write_standard(tmp_path / "tf.bag", n=1).path, topics=TopicConfig(base_frame="chassis"))


# ---------------------------------------------------------------------------- topics
def test_auto_detection_logs_choice(tmp_path, caplog):
    truth = write_standard(tmp_path / "a.bag", n=2)
    with caplog.at_level(logging.INFO, logger="bevloc.io.topics"):
        r = BagReader(truth.path)
    assert r.topics.image == "/cam/image" and r.topics.depth == "/cam/depth" and r.topics.gps == "/gps/fix"
    assert r.topics.camera_info == "/cam/camera_info" and "odometry" in r.topics.auto
    assert "using /cam/image" in caplog.text and "using /odom" in caplog.text


def test_missing_topic_lists_every_topic(tmp_path):
    truth = write_standard(tmp_path / "m.bag", n=2, topics={"image": "/left/image", "depth": "/left/depth_image"})
    with BagWriter(tmp_path / "two.bag") as w:  # two colour topics: ambiguous
        for topic in ("/left/image", "/right/image"):
            w.write_image(topic, T0, smooth_rgb(np.random.default_rng(0)), "cam", compressed=True)
        w.write_camera_info("/left/camera_info", T0, K, W, H, "cam")
    with pytest.raises(TopicNotFoundError) as e:
        BagReader(tmp_path / "two.bag")
    msg = str(e.value)
    for topic, ty in [("/left/image", "CompressedImage"), ("/right/image", "CompressedImage"), ("/left/camera_info", "CameraInfo")]:
        assert topic in msg and ty in msg
    with pytest.raises(TopicNotFoundError, match="/nope"):
        BagReader(truth.path, topics=TopicConfig(image="/nope", auto_detect=False))
    with pytest.raises(TopicNotFoundError, match=r"/odom \(depth\) has type nav_msgs/msg/Odometry"):
        BagReader(truth.path, topics=TopicConfig(depth="/odom"))
    assert isinstance(e.value, KeyError) and isinstance(e.value, BagError)


# ---------------------------------------------------------------------------- memory
def test_memory_bounded_sync_window(tmp_path):
    n = 300
    path = tmp_path / "long.bag"
    depth = np.ones((6, 8), np.float32).tobytes()
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_camera_info("/cam/camera_info", T0, K, 8, 6, "cam")
        img = np.zeros((6, 8, 3), np.uint8)
        for i in range(n):
            t = T0 + 0.1 * i
            w.write_image("/cam/image", t, img, "cam", compressed=False)
            # depth of the same instant, recorded 0.45 s late (a slow stereo pipeline)
            w.write_image_raw("/cam/depth", t, depth, 6, 8, "32FC1", 32, "cam", record_time=t + 0.45)
    r = BagReader(path, max_pending=64)
    frames = sum(1 for _ in r)
    assert frames == n and r.stats.dropped_no_depth == 0
    assert 5 <= r.stats.max_pending <= 8, r.stats  # ~5 colour images wait for their depth
    tight = BagReader(path, max_pending=2)
    assert sum(1 for _ in tight) < n and tight.stats.dropped_no_depth > 0  # the bound wins
    assert tight.stats.max_pending <= 2 + 1 + 2, tight.stats
    it = iter(BagReader(path))
    first = next(it)  # frames stream: the first arrives before the bag is read to the end
    assert first.index == 0 and first.stamp == T0


# ---------------------------------------------------------------------------- writer
def test_writer_atomic_and_input_checks(tmp_path):
    path = tmp_path / "atomic.bag"
    with pytest.raises(RuntimeError, match="boom"):
        with BagWriter(path) as w:
            w.write_odometry("/odom", T0, (0.0, 0.0, 0.0))
            raise RuntimeError("boom")
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with BagWriter(path) as w:
        with pytest.raises(DtypeError, match="rgb"):
            w.write_image("/img", T0, np.zeros((4, 4, 3), np.float32), "cam")
        with pytest.raises(ShapeError, match=r"rgb.*\(H, W, 3\)"):
            w.write_image("/img", T0, np.zeros((4, 4), np.uint8), "cam")
        with pytest.raises(DtypeError, match="depth_m"):
            w.write_depth("/d", T0, np.zeros((4, 4)), "cam")
        with pytest.raises(InvalidValueError, match="stamp"):
            w.write_odometry("/odom", float("nan"), (0, 0, 0))
        with pytest.raises(InvalidValueError, match="rigid"):
            w.write_odometry("/odom", T0, np.eye(4) * 2)
        with pytest.raises(ShapeError, match="covariance"):
            w.write_navsat("/fix", T0, 1.0, 2.0, 3.0, np.eye(2))
        with pytest.raises(ConfigError, match="topic"):
            w.write_odometry("odom", T0, (0, 0, 0))
        w.write_odometry("/odom", T0, (0, 0, 0))
        with pytest.raises(BagError, match="already written with type"):
            w.write_navsat("/odom", T0, 1.0, 2.0, 3.0)
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == ["atomic.bag"]
    with pytest.raises(BagError, match="exists"):
        BagWriter(path)
    with pytest.raises(ConfigError, match="compression"):
        BagWriter(tmp_path / "x", ros2=True, compression="lz4")


def test_lz4_makes_raw_images_smaller(tmp_path):
    sizes = {}
    for comp in ("none", "lz4"):
        p = tmp_path / f"{comp}.bag"
        with BagWriter(p, compression=comp) as w:
            for i in range(10):
                w.write_image("/img", T0 + i, np.zeros((48, 64, 3), np.uint8), "cam", compressed=False)
        sizes[comp] = p.stat().st_size
    assert sizes["lz4"] < sizes["none"] / 4


def test_tf_static_takes_first_stamp(tmp_path):
    path = tmp_path / "tfs.bag"
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_odometry("/odom", T0 + 3, (0, 0, 0))
    assert bag_summary(path).start == T0 + 3


def test_inspect_command(tmp_path, capsys):
    from bevloc.io import cli

    truth = write_standard(tmp_path / "i.bag", n=2)
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    assert cli.run(parser.parse_args([str(truth.path), "--odometry", "/odom"])) == 0
    out = capsys.readouterr().out
    for needle in ("/cam/image", "sensor_msgs/msg/Image", "(auto-detected)", "T_base_cam (base_link <- cam_optical)", "duration:", "32x24"):
        assert needle in out, needle


def test_split_ros1_recording(tmp_path):
    """TartanDrive splits a drive into name_0.bag, name_1.bag, ...: read them as one."""
    rng = np.random.default_rng(2)
    paths, stamps = [tmp_path / "drive_0.bag", tmp_path / "drive_1.bag"], []
    for part, path in enumerate(paths):
        with BagWriter(path) as w:
            if part == 0:
                w.write_tf_static([("base_link", "cam", T_BASE_CAM)])
            for i in range(4):
                t = T0 + 0.1 * (4 * part + i)
                w.write_camera_info("/cam/camera_info", t, K, W, H, "cam")
                w.write_image("/cam/image", t, smooth_rgb(rng), "cam", compressed=False)
                w.write_depth("/cam/depth", t, np.ones((H, W), np.float32), "cam")
                w.write_odometry("/odom", t, (0.1 * i, 0.0, 0.0))
                stamps.append(t)
    frames = list(BagReader(paths))
    assert [f.stamp for f in frames] == stamps
    np.testing.assert_allclose(frames[-1].T_base_cam, T_BASE_CAM, atol=1e-12)
    assert bag_summary(paths).topics["/cam/image"] == ("sensor_msgs/msg/Image", 8)
    with pytest.raises(BagError, match="ROS1 .bag"):
        BagReader([paths[0], tmp_path])


@pytest.mark.parametrize("backend", ["ros1", "ros2-mcap"])
def test_imu_roundtrip(tmp_path, backend):
    from bevloc.io import read_imu

    path = bag_path(tmp_path, backend)
    with BagWriter(path, **BACKENDS[backend]) as w:
        w.write_imu("/imu", T0, [0.1, 0.2, 0.3], [0.0, 0.0, 9.81], orientation=[0, 0, 0.38268343, 0.92387953])
        w.write_imu("/imu", T0 + 0.01, [0.0, 0.0, -0.1], [1.0, 0.0, 9.81])
    imu = read_imu(path)
    np.testing.assert_array_equal(imu.stamps, [T0, T0 + 0.01])
    np.testing.assert_array_equal(imu.angular_velocity, [[0.1, 0.2, 0.3], [0.0, 0.0, -0.1]])
    np.testing.assert_array_equal(imu.linear_acceleration[1], [1.0, 0.0, 9.81])
    np.testing.assert_allclose(imu.orientation[0], [0, 0, 0.38268343, 0.92387953], atol=1e-8)
    assert np.isnan(imu.orientation[1]).all() and imu.frame_id == "imu"  # no orientation given


@pytest.mark.parametrize("backend", ["ros1", "ros2-mcap"])
def test_disparity_image_as_depth(tmp_path, backend):
    rng = np.random.default_rng(4)
    path = bag_path(tmp_path, backend)
    depth = rng.uniform(1.0, 30.0, (H, W)).astype(np.float32)
    depth[:3] = np.nan
    with BagWriter(path, **BACKENDS[backend]) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_camera_info("/multisense/left/image_rect_color/camera_info", T0, K, W, H, "cam")
        w.write_image("/multisense/left/image_rect_color", T0, smooth_rgb(rng), "cam")
        w.write_disparity("/multisense/left/disparity_image", T0, depth, "cam", f=40.0, baseline=0.21)
    r = BagReader(path)
    assert r.topics.depth == "/multisense/left/disparity_image" and "depth" in r.topics.auto
    f = next(iter(r))
    np.testing.assert_array_equal(np.isnan(f.depth), np.isnan(depth))
    np.testing.assert_allclose(f.depth[3:], depth[3:], rtol=1e-6)


def test_coarser_depth_is_resampled(tmp_path):
    rng = np.random.default_rng(6)
    path = tmp_path / "half.bag"
    small = rng.uniform(1, 9, (H // 2, W // 2)).astype(np.float32)
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_camera_info("/cam/camera_info", T0, K, W, H, "cam")
        w.write_image("/cam/image", T0, smooth_rgb(rng), "cam")
        w.write_depth("/cam/depth", T0, small, "cam", encoding="32FC1")
    f = next(iter(BagReader(path)))
    np.testing.assert_array_equal(f.depth, np.repeat(np.repeat(small, 2, 0), 2, 1))
    with pytest.raises(ShapeError, match="registered"):
        next(iter(BagReader(path, resize_depth=False)))


@settings(max_examples=40, deadline=None)
@given(
    h=st.integers(1, 9),
    w=st.integers(1, 9),
    pad=st.integers(0, 5),
    enc=st.sampled_from(["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "16UC1", "32FC1"]),
    big=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_raw_payload_property(h, w, pad, enc, big, seed):
    """Any size, row padding and byte order decodes to what was laid out (no bag needed)."""
    from types import SimpleNamespace

    from bevloc.io.encodings import decode_color, decode_depth

    rng = np.random.default_rng(seed)
    if enc in ("16UC1", "32FC1"):
        vals = rng.uniform(0.001, 60.0, (h, w)).astype(np.float32)
        vals[rng.random((h, w)) < 0.2] = np.nan if enc == "32FC1" else 0.0
        kind = ">" if big else "<"
        arr = (np.nan_to_num(np.rint(vals * 1000), nan=0).astype(kind + "u2") if enc == "16UC1" else vals.astype(kind + "f4"))
        rows = arr.view(np.uint8).reshape(h, -1)
    else:
        ch = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}[enc]
        rows = rng.integers(0, 256, (h, w * ch), dtype=np.uint8)
    data = np.hstack([rows, np.full((h, pad), 0xEE, np.uint8)]).ravel()
    msg = SimpleNamespace(height=h, width=w, encoding=enc, step=rows.shape[1] + pad, is_bigendian=int(big), data=data)
    if enc in ("16UC1", "32FC1"):
        out = decode_depth(msg, "sensor_msgs/msg/Image", "/d")
        expect = arr.astype(np.float32) * (np.float32(1e-3) if enc == "16UC1" else 1)
        expect[expect == 0] = np.nan
        np.testing.assert_array_equal(out, expect)
    else:
        out = decode_color(msg, "sensor_msgs/msg/Image", "/c")
        px = rows.reshape(h, w, -1)
        expect = {"rgb8": px, "bgr8": px[..., ::-1], "rgba8": px[..., :3], "bgra8": px[..., 2::-1], "mono8": np.repeat(px, 3, 2)}[enc]
        np.testing.assert_array_equal(out, expect)


def test_ambiguous_optional_topic_is_reported(tmp_path, caplog):
    truth = write_standard(tmp_path / "g.bag", n=2)
    path = tmp_path / "two_gps.bag"
    with BagWriter(path) as w:  # the standard streams plus two GPS topics
        w.write_tf_static([("base_link", "cam_optical", T_BASE_CAM)])
        for i, t in enumerate(truth.stamps):
            w.write_camera_info("/cam/camera_info", t, K, W, H, "cam_optical")
            w.write_image("/cam/image", t, truth.rgb[i], "cam_optical", compressed=False)
            w.write_depth("/cam/depth", t, truth.depth[i], "cam_optical", encoding="32FC1")
            for topic in ("/gps/a", "/gps/b"):
                w.write_navsat(topic, t, 40.0, -80.0, 300.0)
    with caplog.at_level(logging.WARNING, logger="bevloc.io.topics"):
        r = BagReader(path)
    assert r.topics.gps is None and "2 candidates (/gps/a, /gps/b)" in caplog.text
    assert all(f.gps is None for f in r) and r.stats.no_gps == 2
    assert next(iter(BagReader(path, topics=TopicConfig(gps="/gps/b")))).gps.latitude == 40.0
