"""bevloc.fusion: the GTSAM graph on a simulated drive, its factors, the GPS schedule and P0."""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bevloc import errors
from bevloc.fusion import chi2_2dof_threshold, FusionConfig, GpsSchedule, IsamConfig, parse_gps_mode, parse_outages, RateLimiter
from bevloc.fusion.graph import FusionGraph
from bevloc.fusion.initial import gps_to_world, heading_from_track, WorldFix
from bevloc.fusion.factors import (
    body_to_world_covariance,
    message_increment_covariance,
    position_factor,
    world_to_body_covariance,
    yaw_factor,
)
from reference.fusion_sim import E0, N0, dead_reckoning, position_rmse, simulate_drive, simulate_registration
from bevloc.types import Registration, wrap_angle



# ------------------------------------------------------------------------------- simulation
SIGMA_REG = 1.5  # registration noise, m per axis


def run_fused_drive():
    """Run the graph over a simulated drive with noisy registrations and ~6 % gross outliers."""
    drive = simulate_drive(seed=1)
    rng = np.random.default_rng(7)
    graph = FusionGraph(FusionConfig(gps_mode="first"))
    truth = []  # (is_outlier, record)
    online = []
    for k, stamp in enumerate(drive.t):
        fix = WorldFix(stamp, drive.gt[k, :2] + rng.normal(0.0, 1.0, 2), np.eye(2)) if k == 0 else None
        graph.add_frame(stamp, drive.odom[k], gps=fix)
        if graph.registration_due(stamp):
            outlier = len(truth) % 16 == 5
            reg = simulate_registration(drive, k, rng, SIGMA_REG, outlier)
            truth.append((outlier, graph.add_registration(reg)))
        online.append(graph.estimate())
    return drive, graph, truth, online


@pytest.fixture(scope="module")
def fused():
    return run_fused_drive()


def test_fused_trajectory_beats_odometry(fused):
    drive, graph, _, online = fused
    traj = graph.trajectory()
    fused_rmse = position_rmse(traj[:, 1:3], drive.gt[:, :2])
    odom_rmse = position_rmse(dead_reckoning(drive, traj[0, 1:]), drive.gt[:, :2])
    assert odom_rmse > 10.0  # the drift is real
    assert fused_rmse < 1.0
    assert fused_rmse < odom_rmse / 10.0
    # the online (filtered) estimates, one per frame, also stay close
    online_xy = np.array([[e.x, e.y] for e in online])
    assert position_rmse(online_xy, drive.gt[:, :2]) < 1.5
    yaw_err = np.abs(wrap_angle(traj[:, 3] - drive.gt[:, 2]))
    assert np.sqrt(np.mean(yaw_err**2)) < 0.05


def test_gross_outliers_are_gated(fused):
    _, graph, truth, _ = fused
    outliers = [r for o, r in truth if o]
    inliers = [r for o, r in truth if not o]
    assert len(outliers) >= 10
    assert all(not r.accepted and r.reason.startswith("gate:") for r in outliers)
    assert all(r.mahalanobis2 > chi2_2dof_threshold(0.997) for r in outliers)
    assert sum(not r.accepted for r in inliers) <= 0.03 * len(inliers)
    assert graph.registrations == [r for _, r in truth]


def test_registrations_at_the_configured_rate(fused):
    drive, _, truth, _ = fused
    stamps = np.array([r.stamp for _, r in truth])
    assert len(stamps) == pytest.approx(len(drive.t) / 2, abs=1)  # 10 Hz frames, 5 Hz registrations
    assert np.allclose(np.diff(stamps), 0.2, atol=1e-6)


def test_isam2_and_levenberg_marquardt_agree(fused):
    drive, graph, _, _ = fused
    traj = graph.trajectory()
    smoothed = graph.smooth()
    lm = np.array([[e.x, e.y, e.yaw] for e in smoothed])
    assert len(smoothed) == len(drive.t)
    assert np.max(np.hypot(*(lm[:, :2] - traj[:, 1:3]).T)) < 0.25
    assert np.max(np.abs(wrap_angle(lm[:, 2] - traj[:, 3]))) < 0.01
    assert position_rmse(lm[:, :2], drive.gt[:, :2]) < 1.0
    for e in smoothed[::50]:
        assert e.covariance.shape == (3, 3)
        assert np.all(np.linalg.eigvalsh(e.covariance) > 0)
    assert np.isnan(graph.smooth(covariances=False)[0].covariance).all()


def test_online_covariance_is_consistent():
    """With noise that matches the models, the normalised position error is ~ chi2(2) (mean 2)."""
    cfg = FusionConfig(gps_mode="first", robust_kernel=None, registration_sigma_floor_m=0.0)
    drive = simulate_drive(seed=5, duration=40.0, noise_model=cfg)
    rng = np.random.default_rng(11)
    graph = FusionGraph(cfg)
    d2, d2_yaw = [], []
    for k, stamp in enumerate(drive.t):
        fix = WorldFix(stamp, drive.gt[k, :2] + rng.normal(0.0, 1.0, 2), np.eye(2)) if k == 0 else None
        graph.add_frame(stamp, drive.odom[k], gps=fix)
        if graph.registration_due(stamp):
            z = drive.gt[k, :2] + rng.normal(0.0, SIGMA_REG, 2)
            graph.add_registration(Registration(stamp, z[0], z[1], 0.0, np.eye(2) * SIGMA_REG**2, None, 1.0, True))
        e = graph.estimate()
        nu = np.array([e.x, e.y]) - drive.gt[k, :2]
        d2.append(nu @ np.linalg.solve(e.covariance[:2, :2], nu))
        d2_yaw.append(wrap_angle(e.yaw - drive.gt[k, 2]) ** 2 / e.covariance[2, 2])
    assert 1.0 < np.mean(d2) < 3.5
    assert 0.3 < np.mean(d2_yaw) < 2.5


# ------------------------------------------------------------------------------- factors
def _numerical_jacobian(err, pose: gtsam.Pose2, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        cols.append((err(pose.retract(d)) - err(pose.retract(-d))) / (2 * h))
    return np.stack(cols, axis=1)


@given(
    x=st.floats(-100, 100), y=st.floats(-100, 100), th=st.floats(-3.1, 3.1),
    zx=st.floats(-100, 100), zy=st.floats(-100, 100),
)
@settings(max_examples=25, deadline=None)
def test_position_factor_error_and_jacobian_are_world_frame(x, y, th, zx, zy):
    pose = gtsam.Pose2(x, y, th)
    factor = position_factor(0, np.array([zx, zy]), np.eye(2))

    def err(p: gtsam.Pose2) -> np.ndarray:
        v = gtsam.Values()
        v.insert(0, p)
        return factor.unwhitenedError(v)

    np.testing.assert_allclose(err(pose), [x - zx, y - zy], atol=1e-9)
    values = gtsam.Values()
    values.insert(0, pose)
    jac, b = factor.linearize(values).jacobian()  # unit noise: whitened == raw
    np.testing.assert_allclose(jac, _numerical_jacobian(err, pose), atol=1e-5)
    c, s = math.cos(th), math.sin(th)
    np.testing.assert_allclose(jac, [[c, -s, 0.0], [s, c, 0.0]], atol=1e-9)
    np.testing.assert_allclose(b, -err(pose), atol=1e-9)


def test_pose_prior_error_is_body_frame_unlike_translation_prior():
    """PriorFactorPose2 measures the offset along the robot's axes; the translation prior in ENU."""
    pose = gtsam.Pose2(10.0, 20.0, math.pi / 2)  # facing north
    z = np.array([11.0, 20.0])  # measured 1 m east of the pose
    values = gtsam.Values()
    values.insert(0, pose)
    world = position_factor(0, z, np.eye(2)).unwhitenedError(values)
    body = gtsam.PriorFactorPose2(0, gtsam.Pose2(z[0], z[1], math.pi / 2), gtsam.noiseModel.Unit.Create(3))
    body_err = body.unwhitenedError(values)
    np.testing.assert_allclose(world, [-1.0, 0.0], atol=1e-12)  # 1 m west of z, east axis
    np.testing.assert_allclose(body_err[:2], [0.0, 1.0], atol=1e-9)  # the same 1 m on the robot's left axis
    # hence an anisotropic world covariance (tight east, loose north) weighs them differently
    cov = np.diag([0.1**2, 10.0**2])
    w_world = position_factor(0, z, cov).error(values)
    w_body = gtsam.PriorFactorPose2(
        0, gtsam.Pose2(z[0], z[1], math.pi / 2), gtsam.noiseModel.Diagonal.Sigmas([0.1, 10.0, 1.0])
    ).error(values)
    assert w_world == pytest.approx(0.5 * 1.0 / 0.1**2)  # 50: a 10-sigma error east
    assert w_body == pytest.approx(0.5 * 1.0 / 10.0**2, rel=1e-6)  # 0.005: wrongly read as north


def test_yaw_factor_error_wraps_and_jacobian():
    factor = yaw_factor(0, math.pi - 0.05, 0.1)
    pose = gtsam.Pose2(1.0, 2.0, -math.pi + 0.05)

    def err(p: gtsam.Pose2) -> np.ndarray:
        v = gtsam.Values()
        v.insert(0, p)
        return factor.unwhitenedError(v)

    np.testing.assert_allclose(err(pose), [0.1], atol=1e-9)  # across the +-pi seam
    values = gtsam.Values()
    values.insert(0, pose)
    jac, _ = factor.linearize(values).jacobian()
    np.testing.assert_allclose(jac / 10.0, _numerical_jacobian(err, pose), atol=1e-6)  # whitened by 1/0.1


@given(th=st.floats(-math.pi, math.pi), a=st.floats(0.01, 10), b=st.floats(0.01, 10), c=st.floats(1e-4, 1))
@settings(max_examples=25, deadline=None)
def test_covariance_rotation_round_trip(th, a, b, c):
    body = np.diag([a, b, c])
    world = body_to_world_covariance(body, th)
    np.testing.assert_allclose(world_to_body_covariance(world, th), body, atol=1e-9)
    assert np.trace(world) == pytest.approx(np.trace(body))


def test_estimate_covariance_is_rotated_into_the_world_frame():
    # P0 facing north with a GPS covariance loose east (9 m^2), tight north (1 m^2)
    graph = FusionGraph(FusionConfig(gps_mode="first", initial_yaw=math.pi / 2, initial_yaw_sigma_rad=0.1))
    graph.add_frame(0.0, np.zeros(3), gps=WorldFix(0.0, np.array([E0, N0]), np.diag([9.0, 1.0])))
    est = graph.estimate()
    np.testing.assert_allclose(est.covariance, np.diag([9.0, 1.0, 0.01]), atol=1e-9)
    body = graph._isam.marginalCovariance(0)  # gtsam's own marginal: body axes (forward=north, left=west)
    np.testing.assert_allclose(body, np.diag([1.0, 9.0, 0.01]), atol=1e-9)


def test_message_covariance_growth_rotated_into_body_frame():
    cfg = FusionConfig()
    prev = np.diag([1.0, 1.0, 0.01])
    cur = prev + np.diag([0.04, 0.0, 0.0])  # grew along east
    body = message_increment_covariance(prev, cur, math.pi / 2, cfg)  # robot faces north: east is its right
    floor = np.diag([cfg.odom_sigma_floor_m**2] * 2 + [cfg.odom_sigma_floor_rad**2])
    np.testing.assert_allclose(body - floor, np.diag([0.0, 0.04, 0.0]), atol=1e-12)
    assert message_increment_covariance(prev, prev, 0.3, cfg) is None  # constant covariance: no growth


# ------------------------------------------------------------------------------- GPS schedule
def test_parse_gps_mode():
    assert parse_gps_mode("first").kind == "first"
    assert parse_gps_mode(" NONE ").kind == "none"
    assert parse_gps_mode("all").kind == "all"
    spec = parse_gps_mode("every:10")
    assert (spec.kind, spec.period_s) == ("every", 10.0)
    assert parse_gps_mode("every:0.5").period_s == 0.5
    for bad in ("every:0", "every:-3", "every:", "every:x", "sometimes", ""):
        with pytest.raises(errors.ConfigError, match="gps_mode"):
            parse_gps_mode(bad)


def test_parse_outages():
    assert parse_outages("60-120, 10-20") == ((10.0, 20.0), (60.0, 120.0))
    assert parse_outages("") == ()
    for bad in ("5-3", "1-2-3", "a-b", "7"):
        with pytest.raises(errors.ConfigError, match="gps_outages"):
            parse_outages(bad)


def _used(schedule: GpsSchedule, stamps) -> list[float]:
    return [float(s) for s in stamps if schedule.use(float(s))]


def test_gps_schedule_decisions():
    stamps = 100.0 + np.arange(0, 351) / 10.0  # 35 s of fixes at 10 Hz
    assert _used(GpsSchedule("every:10"), stamps) == pytest.approx([100.0, 110.0, 120.0, 130.0])
    assert _used(GpsSchedule("first"), stamps) == [100.0]
    assert _used(GpsSchedule("none"), stamps) == []
    assert len(_used(GpsSchedule("all"), stamps)) == len(stamps)
    # an outage from 15 s to 25 s: the 120 s fix is lost, the first one after the outage is used
    assert _used(GpsSchedule("every:10", ((15.0, 25.0),)), stamps) == pytest.approx([100.0, 110.0, 125.0, 135.0])
    # an outage at the start delays the first fix
    assert _used(GpsSchedule("first", ((0.0, 5.0),)), stamps) == pytest.approx([105.0])


def test_rate_limiter_tolerates_jitter():
    rate = RateLimiter(5.0)
    stamps = np.arange(0, 50) / 10.0 + np.random.default_rng(0).normal(0, 0.004, 50)
    passed = []
    for s in stamps:
        if rate.due(s):
            rate.mark(s)
            passed.append(s)
    assert len(passed) == 25


def test_gps_every_10s_in_the_graph():
    drive = simulate_drive(seed=2, duration=35.0)
    graph = FusionGraph(FusionConfig(gps_mode="every:10"))
    for k, stamp in enumerate(drive.t):
        graph.add_frame(stamp, drive.odom[k], gps=WorldFix(stamp, drive.gt[k, :2], np.eye(2) * 0.25))
    assert graph.n_gps_factors == 3  # 10, 20, 30 s; the 0 s fix is P0's prior
    traj = graph.trajectory()
    assert position_rmse(traj[:, 1:3], drive.gt[:, :2]) < position_rmse(dead_reckoning(drive, traj[0, 1:]), drive.gt[:, :2])


# ------------------------------------------------------------------------------- initial pose
@dataclass
class Fix:
    latitude: float
    longitude: float
    position_covariance: np.ndarray
    status: int = 0


def test_initial_pose_from_latlon_fix_and_odometry_yaw():
    pyproj = pytest.importorskip("pyproj")
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32617", always_xy=True)
    to_ll = pyproj.Transformer.from_crs("EPSG:32617", "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(E0 + 12.0, N0 - 5.0)
    graph = FusionGraph(FusionConfig(gps_mode="first"), to_world=lambda la, lo: to_utm.transform(lo, la))
    cov = np.diag([0.5, 0.5, 4.0])
    assert graph.add_frame(0.0, np.array([1.0, 2.0, 0.7]), gps=Fix(lat, lon, cov)) == 0
    p0 = graph.initial_pose
    assert (p0.x, p0.y, p0.heading_source) == (pytest.approx(E0 + 12.0), pytest.approx(N0 - 5.0), "odometry")
    assert p0.yaw == pytest.approx(0.7)
    np.testing.assert_allclose(p0.position_covariance, np.diag([0.5, 0.5]))
    # no fix (status -1) gives no P0 and the frame is dropped
    g2 = FusionGraph(FusionConfig(), to_world=lambda la, lo: to_utm.transform(lo, la))
    assert g2.add_frame(0.0, np.zeros(3), gps=Fix(lat, lon, cov, status=-1)) is None
    assert g2.n_dropped_frames == 1 and not g2.initialized and g2.n_gps_invalid == 1
    g3 = FusionGraph(FusionConfig(), to_world=lambda la, lo: (float("inf"), float("inf")))  # outside the CRS
    assert g3.add_frame(0.0, np.zeros(3), gps=Fix(lat, lon, cov)) is None and g3.stats()["gps_invalid"] == 1


def test_initial_heading_from_gps_track():
    # odometry frame rotated 1 rad against the world, so its yaw is useless for the heading
    drive = simulate_drive(seed=3, duration=30.0, odom_yaw_offset=1.0)
    rng = np.random.default_rng(4)
    graph = FusionGraph(FusionConfig(gps_mode="first", yaw_from_odometry=False, heading_min_travel_m=8.0))
    keys = []
    for k, stamp in enumerate(drive.t):
        fix = WorldFix(stamp, drive.gt[k, :2] + rng.normal(0.0, 0.3, 2), np.eye(2) * 0.09)
        keys.append(graph.add_frame(stamp, drive.odom[k], gps=fix))
    p0 = graph.initial_pose
    assert p0.heading_source == "gps_track"
    assert abs(wrap_angle(p0.yaw - drive.gt[0, 2])) < 0.05
    first = next(i for i, key in enumerate(keys) if key is not None)
    assert first > 0 and keys[first] == first  # buffered frames became keyframes 0..first
    assert len(graph) == len(drive.t) and graph.n_dropped_frames == 0
    assert graph.n_gps_factors == 0  # "first": the track only gave the heading


@given(yaw=st.floats(-3.1, 3.1), reverse=st.booleans())
@settings(max_examples=25, deadline=None)
def test_heading_from_track_noise_free(yaw, reverse):
    # a curve in the body frame of P0, driven forwards or backwards
    s = np.linspace(0.5, 10.0, 12)
    path = np.stack([s, 0.05 * s**2], axis=1) * (-1.0 if reverse else 1.0)
    c, si = math.cos(yaw), math.sin(yaw)
    gps = path @ np.array([[c, si], [-si, c]])  # rows rotated by R(yaw)
    est, sigma = heading_from_track(path, gps, 1.0)
    assert abs(wrap_angle(est - yaw)) < 1e-9
    assert 0.0 < sigma < 0.5


# ------------------------------------------------------------------------------- registrations
def _straight(graph: FusionGraph, n: int = 20) -> None:
    for k in range(n):
        fix = WorldFix(0.0, np.array([E0, N0]), np.eye(2) * 0.01) if k == 0 else None
        graph.add_frame(0.1 * k, np.array([0.1 * k, 0.0, 0.0]), gps=fix)


def test_registration_records_and_gate_reset():
    graph = FusionGraph(FusionConfig(gps_mode="first", gate_reset_after=3))
    _straight(graph)
    rej = Registration(1.9, E0, N0, 0.0, np.full((2, 2), np.nan), None, 0.1, False, "ambiguous peak")
    assert graph.add_registration(rej).reason == "matcher: ambiguous peak"
    far = Registration(5.0, E0, N0, 0.0, np.eye(2), None, 1.0, True)
    rec = graph.add_registration(far)
    assert (rec.accepted, rec.key) == (False, None) and rec.reason.startswith("no keyframe")
    offset = [graph.add_registration(Registration(1.9, E0 + 51.9, N0, 0.0, np.eye(2), None, 1.0, True)) for _ in range(4)]
    assert [r.accepted for r in offset] == [False, False, False, True]  # the 4th passes after 3 gated
    assert all(r.key == 19 for r in offset)


def _drive_east(graph: FusionGraph, regs, n: int = 120, speed: float = 1.0) -> list:
    """Drive east at ``speed`` m/s (10 Hz frames, GPS at the start only); ``regs(k)`` gives the
    registration (x, y) at frame k or None. Returns the records in order."""
    recs = []
    for k in range(n):
        t = 0.1 * k
        fix = WorldFix(0.0, np.array([E0, N0]), np.eye(2) * 0.25) if k == 0 else None
        graph.add_frame(t, np.array([speed * t, 0.0, 0.0]), gps=fix)
        z = regs(k)
        if z is not None:
            recs.append(graph.add_registration(Registration(t, z[0], z[1], 0.0, np.eye(2) * 0.5, None, 1.0, True)))
    return recs


def test_motion_confirmation_admits_registrations_that_move_with_odometry():
    graph = FusionGraph(FusionConfig(gps_mode="first", confirm_travel_m=5.0))
    rng = np.random.default_rng(3)
    recs = _drive_east(graph, lambda k: (E0 + 0.1 * k + rng.normal(0, 0.3), N0 + rng.normal(0, 0.3)) if k % 2 else None)
    # nothing is confirmed before the robot has travelled 5 m (the first ones are held, and
    # confirmed later); afterwards each one is confirmed when it arrives
    assert all(not rec.accepted for rec in recs if rec.stamp < 4.95)
    assert not recs[0].accepted and recs[0].reason.startswith("held")
    assert graph.registrations[0].accepted and graph.registrations[0].reason == "ok: confirmed later"
    late = [rec for rec in recs if rec.stamp > 5.5]
    assert late and all(rec.accepted and rec.reason == "ok" for rec in late)
    assert graph.stats()["registration_outcomes"].get("accepted") >= len(recs) - 10


def test_motion_confirmation_rejects_registrations_stuck_on_one_place():
    # the robot drives east at 1 m/s while every registration reports the start (a landmark the
    # matcher locks onto): plain fusion is dragged back, the confirmation keeps them out
    stuck = lambda k: (E0, N0) if k % 2 else None  # noqa: E731
    plain = FusionGraph(FusionConfig(gps_mode="first", odom_sigma_per_m=0.2))
    _drive_east(plain, stuck)
    held = FusionGraph(FusionConfig(gps_mode="first", odom_sigma_per_m=0.2, confirm_travel_m=5.0))
    _drive_east(held, stuck)
    truth = E0 + 11.9
    assert abs(plain.estimate().x - truth) > 1.5  # (the gate stops the rest)
    assert abs(held.estimate().x - truth) < 0.5
    assert held.stats()["registration_outcomes"].get("accepted", 0) == 0
    assert held.stats()["unconfirmed_registrations"] == sum(r.reason.startswith("held") for r in held.registrations) > 0
    assert all(r.reason.startswith(("held", "gate")) for r in held.registrations)


def test_registration_yaw_factor_corrects_heading():
    cfg = FusionConfig(gps_mode="first", use_registration_yaw=True, initial_yaw=0.3, initial_yaw_sigma_rad=0.5)
    graph = FusionGraph(cfg)
    for k in range(10):
        fix = WorldFix(0.0, np.array([E0, N0]), np.eye(2) * 0.01) if k == 0 else None
        graph.add_frame(0.1 * k, np.array([0.1 * k, 0.0, 0.0]), gps=fix)
        graph.add_registration(Registration(0.1 * k, E0 + 0.1 * k, N0, 0.0, np.eye(2) * 0.01, 1e-4, 1.0, True))
    assert abs(graph.estimate().yaw) < 0.03


def test_bad_inputs_raise_typed_errors():
    graph = FusionGraph(FusionConfig(gps_mode="first"))
    with pytest.raises(errors.ShapeError, match=r"odom: expected shape \(3,\)"):
        graph.add_frame(0.0, np.zeros(2))
    with pytest.raises(errors.InvalidValueError, match="odom: expected finite"):
        graph.add_frame(0.0, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(errors.InvalidValueError, match="odom: every frame needs odometry"):
        graph.add_frame(0.0, None)
    with pytest.raises(errors.ShapeError, match="odom_covariance"):
        graph.add_frame(0.0, np.zeros(3), odom_covariance=np.eye(2))
    with pytest.raises(errors.ConfigError, match="to_world"):
        graph.add_frame(0.0, np.zeros(3), gps=Fix(40.0, -80.0, np.eye(3)))
    _straight(graph, 3)
    with pytest.raises(errors.InvalidValueError, match="stamp: frames must come in increasing time order"):
        graph.add_frame(0.1, np.zeros(3))
    with pytest.raises(errors.InvalidValueError, match="registration.covariance: covariance has non-finite"):
        graph.add_registration(Registration(0.2, E0, N0, 0.0, np.full((2, 2), np.nan), None, 1.0, True))
    with pytest.raises(errors.InvalidValueError, match="not positive semidefinite"):
        graph.add_registration(Registration(0.2, E0, N0, 0.0, np.diag([1.0, -1.0]), None, 1.0, True))
    with pytest.raises(errors.ShapeError, match=r"registration.covariance: expected shape \(2, 2\)"):
        graph.add_registration(Registration(0.2, E0, N0, 0.0, np.eye(3), None, 1.0, True))
    with pytest.raises(errors.InvalidValueError, match="key"):
        graph.estimate(99)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"robust_kernel": "tukey"}, "robust_kernel"),
        ({"gate_probability": 1.5}, "gate_probability"),
        ({"gps_mode": "every:-1"}, "gps_mode"),
        ({"gps_mode": "none"}, "initial_position"),
        ({"gps_mode": "none", "initial_position": (1.0, 2.0), "yaw_from_odometry": False}, "initial_yaw"),
        ({"gps_outages": ((5.0, 1.0),)}, "gps_outages"),
        ({"odom_sigma_floor_m": 0.0}, "odom_sigma_floor_m"),
        ({"odom_covariance": "bag"}, "odom_covariance"),
        ({"registration_rate_hz": float("nan")}, "registration_rate_hz"),
        ({"confirm_travel_m": 30.0}, "confirm_travel_m"),
        ({"confirm_travel_m": -1.0}, "confirm_travel_m"),
        ({"confirm_odom_drift": -0.1}, "confirm_odom_drift"),
        ({"confirm_probability": 1.0}, "confirm_probability"),
        ({"cross_check_probability": 0.0}, "cross_check_probability"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(errors.ConfigError, match=field):
        FusionConfig(**kwargs)


def test_isam_config_validation():
    with pytest.raises(errors.ConfigError, match="isam.factorization"):
        IsamConfig(factorization="LU")
    with pytest.raises(errors.ConfigError, match="isam.relinearize_skip"):
        IsamConfig(relinearize_skip=0)


def test_chi2_threshold():
    assert chi2_2dof_threshold(0.997) == pytest.approx(11.6183, abs=1e-3)
    assert chi2_2dof_threshold(0.95) == pytest.approx(5.9915, abs=1e-3)


def test_gate_prediction_matches_the_isam2_marginal():
    """The gate's predicted covariance of a not-yet-added keyframe equals iSAM2's after the update."""
    drive = simulate_drive(seed=6, duration=5.0)
    graph = FusionGraph(FusionConfig(gps_mode="first"))
    for k, stamp in enumerate(drive.t):
        fix = WorldFix(stamp, drive.gt[k, :2], np.eye(2)) if k == 0 else None
        graph.add_frame(stamp, drive.odom[k], gps=fix)
        if k in (10, 30):
            graph.add_registration(Registration(stamp, *drive.gt[k, :2], 0.0, np.eye(2), None, 1.0, True))
    key = len(graph) - 1
    pose, predicted = graph._predict(key)
    assert graph._new_values.exists(key)  # it really was a prediction
    graph._flush()
    np.testing.assert_allclose(predicted, graph._isam.marginalCovariance(key), rtol=1e-6, atol=1e-12)
    updated = graph._isam.calculateEstimatePose2(key)
    assert np.hypot(pose.x() - updated.x(), pose.y() - updated.y()) < 1e-6


def test_gps_outage_and_no_gps_in_the_graph():
    drive = simulate_drive(seed=2, duration=35.0)
    fixes = [WorldFix(s, drive.gt[k, :2], np.eye(2) * 0.25) for k, s in enumerate(drive.t)]
    outage = FusionGraph(FusionConfig(gps_mode="every:10", gps_outages=((5.0, 25.0),)))
    for k, stamp in enumerate(drive.t):
        outage.add_frame(stamp, drive.odom[k], gps=fixes[k])
    assert outage.n_gps_factors == 2  # 25 s (first after the outage) and 35 s
    start = tuple(drive.gt[0, :2])
    none = FusionGraph(FusionConfig(gps_mode="none", initial_position=start, initial_position_sigma_m=0.5))
    for k, stamp in enumerate(drive.t):
        none.add_frame(stamp, drive.odom[k], gps=fixes[k])
    assert none.n_gps_factors == 0 and none.initial_pose.heading_source == "odometry"
    np.testing.assert_allclose(none.trajectory()[0, 1:3], start, atol=1e-6)


def test_odometry_message_covariance_is_used():
    """A growing message covariance makes the odometry weak, so a registration pulls harder."""
    def run(odom_cov_growth: float | None) -> float:
        graph = FusionGraph(FusionConfig(gps_mode="first", initial_yaw=0.0, gate_probability=None))
        for k in range(11):
            fix = WorldFix(0.0, np.array([E0, N0]), np.eye(2) * 1e-4) if k == 0 else None
            cov = None if odom_cov_growth is None else np.eye(3) * (1e-4 + odom_cov_growth * k)
            graph.add_frame(0.1 * k, np.array([0.1 * k, 0.0, 0.0]), odom_covariance=cov, gps=fix)
        graph.add_registration(Registration(1.0, E0 + 1.0, N0 + 2.0, 0.0, np.eye(2) * 0.25, None, 1.0, True))
        return graph.estimate().y - N0

    configured, constant, growing = run(None), run(0.0), run(0.5)
    assert constant == pytest.approx(configured, abs=1e-9)  # no growth: the configured model
    assert growing > 1.5 > configured  # loose odometry: the registration wins


def test_heading_from_a_gps_track_that_starts_after_p0():
    """P0's position given by the user, GPS only from 3 s on: the track's heading is carried back to P0."""
    drive = simulate_drive(seed=8, duration=30.0, odom_yaw_offset=-2.0)
    cfg = FusionConfig(gps_mode="first", yaw_from_odometry=False, initial_position=tuple(drive.gt[0, :2]))
    graph = FusionGraph(cfg)
    for k, stamp in enumerate(drive.t):
        fix = WorldFix(stamp, drive.gt[k, :2], np.eye(2) * 0.01) if stamp >= 3.0 else None
        graph.add_frame(stamp, drive.odom[k], gps=fix)
    p0 = graph.initial_pose
    assert p0.heading_source == "gps_track" and p0.stamp == 0.0
    assert abs(wrap_angle(p0.yaw - drive.gt[0, 2])) < 0.03
    assert len(graph) == len(drive.t)


@pytest.mark.parametrize(
    "kernel, expected",
    [
        (None, 0.5 * 10.0**2),  # Gaussian: 0.5 d^2
        ("huber", 1.345 * 10.0 - 0.5 * 1.345**2),  # linear beyond k
        ("cauchy", 0.5 * 1.345**2 * math.log1p((10.0 / 1.345) ** 2)),  # logarithmic
    ],
)
def test_robust_kernels_bound_a_10_sigma_registration(kernel, expected):
    values = gtsam.Values()
    values.insert(0, gtsam.Pose2(0.0, 0.0, 0.3))
    factor = position_factor(0, np.array([0.0, 20.0]), np.eye(2) * 4.0, kernel, 1.345)  # 10 sigma north
    assert factor.error(values) == pytest.approx(expected, rel=1e-6)


def test_gps_fix_covariance_fallbacks():
    cfg = FusionConfig(gps_sigma_m=3.0)
    to_world = lambda la, lo: (lo * 1000.0, la * 1000.0)  # noqa: E731 (a toy projection)
    unknown = gps_to_world(1.0, Fix(2.0, 1.0, np.zeros((3, 3))), to_world, cfg)
    np.testing.assert_allclose(unknown.xy, [1000.0, 2000.0])
    np.testing.assert_allclose(unknown.covariance, np.eye(2) * 9.0)  # all-zero: "unknown" in NavSatFix
    given_cov = gps_to_world(1.0, Fix(2.0, 1.0, np.diag([0.5, 0.7, 9.0])), to_world, cfg)
    np.testing.assert_allclose(given_cov.covariance, np.diag([0.5, 0.7]))
    assert gps_to_world(1.0, Fix(float("nan"), 1.0, np.eye(3)), to_world, cfg) is None
    ignored = gps_to_world(1.0, Fix(2.0, 1.0, np.eye(3)), to_world, FusionConfig(gps_use_message_covariance=False))
    np.testing.assert_allclose(ignored.covariance, np.eye(2) * 4.0)


def test_stats_summarise_the_run(fused):
    _, graph, truth, _ = fused
    st = graph.stats()
    assert st["keyframes"] == len(graph) and st["registrations"] == len(truth)
    assert st["registration_outcomes"]["accepted"] == sum(r.accepted for _, r in truth)
    assert st["registration_outcomes"]["gate"] == sum(r.reason.startswith("gate") for _, r in truth)
    assert st["heading_source"] == "odometry" and st["gps_factors"] == 0


def test_command_line_options():
    import argparse

    from bevloc.fusion.args import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = config_from_args(parser.parse_args(
        ["--gps", "First", "--gps-outage", "60-120", "--initial-yaw", "90", "--odom-not-enu", "--robust", "none"]
    ))
    assert (cfg.gps_mode, cfg.gps_outages, cfg.yaw_from_odometry, cfg.robust_kernel) == ("first", ((60.0, 120.0),), False, None)
    assert cfg.initial_yaw == pytest.approx(math.pi / 2)
    base = FusionConfig(gps_sigma_m=4.0)
    assert config_from_args(parser.parse_args([]), base) == base  # nothing given: the base unchanged
    with pytest.raises(errors.ConfigError, match="gps_mode"):
        config_from_args(parser.parse_args(["--gps", "every:0"]))
    with pytest.raises(errors.ConfigError, match="registration_rate_hz"):
        config_from_args(parser.parse_args(["--registration-rate", "-5"]))


def test_settings_import_without_gtsam():
    import subprocess
    import sys

    code = "import sys, bevloc.fusion.args, bevloc.fusion as f; f.FusionConfig(); print('gtsam' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_finalize_registrations_rewrites_held_rows(tmp_path):
    import csv

    from bevloc.localize.outputs import UNCONFIRMED, TrajectoryWriter, finalize_registrations
    from bevloc.types import Estimate

    graph = FusionGraph(FusionConfig(gps_mode="first", confirm_travel_m=5.0))
    rng = np.random.default_rng(0)
    writer = TrajectoryWriter(tmp_path)
    for k in range(120):
        t = 0.1 * k
        fix = WorldFix(0.0, np.array([E0, N0]), np.eye(2) * 0.25) if k == 0 else None
        graph.add_frame(t, np.array([t, 0.0, 0.0]), gps=fix)
        reg = status = None
        if k % 2:
            # moving with the robot, except a stretch stuck at one place
            z = (E0 + 2.0, N0) if 80 <= k < 90 else (E0 + t + rng.normal(0, 0.2), N0 + rng.normal(0, 0.2))
            reg = Registration(t, z[0], z[1], 0.0, np.eye(2) * 0.5, None, 1.0, True)
            status = graph.add_registration(reg).reason
        writer.write(graph.estimate(), np.array([t, 0.0, 0.0]), reg, status)
    writer.close()
    before = list(csv.DictReader((tmp_path / "trajectory.csv").open(newline="")))
    assert sum(r["reg_status"].startswith("held") for r in before) > 5
    assert finalize_registrations(tmp_path / "trajectory.csv", graph.registrations) > 0
    after = list(csv.DictReader((tmp_path / "trajectory.csv").open(newline="")))
    assert [r["stamp"] for r in after] == [r["stamp"] for r in before]
    tried = [r for r in after if r["reg_tried"] == "1"]
    assert not any(r["reg_status"].startswith("held") for r in after)
    assert any(r["reg_status"] == "ok: confirmed later" and r["reg_accepted"] == "1" for r in tried)
    stuck = [r for r in tried if abs(float(r["reg_x"]) - (E0 + 2.0)) < 1e-3 and float(r["stamp"]) > 7.9]
    assert stuck and all(r["reg_accepted"] == "0" and (r["reg_status"] == UNCONFIRMED or r["reg_status"].startswith("gate")) for r in stuck)
    assert sum(r["reg_accepted"] == "1" for r in tried) == sum(r.accepted for r in graph.registrations)


def test_sources_have_their_own_motion_confirmation_and_a_shared_record(tmp_path):
    import csv

    from bevloc.localize.outputs import TrajectoryWriter, finalize_registrations, write_registrations

    graph = FusionGraph(FusionConfig(gps_mode="first", confirm_travel_m=None))
    writer = TrajectoryWriter(tmp_path)
    for k in range(100):
        t = 0.1 * k
        fix = WorldFix(0.0, np.array([E0, N0]), np.eye(2) * 0.25) if k == 0 else None
        graph.add_frame(t, np.array([t, 0.0, 0.0]), gps=fix)
        shown = (None, None, None)
        if k % 2:
            tried = []
            for source, travel in (("classical", 0.0), ("learned", 5.0)):
                reg = Registration(t, E0 + t, N0, 0.0, np.eye(2) * 0.5, None, 1.0, True)
                tried.append((source, reg, graph.add_registration(reg, source, travel).reason))
            shown = next((x for x in tried if x[2] == "ok"), tried[-1])
        writer.write(graph.estimate(), np.array([t, 0.0, 0.0]), shown[1], shown[2], shown[0])
    writer.close()
    cl = [r for r in graph.registrations if r.source == "classical"]
    le = [r for r in graph.registrations if r.source == "learned"]
    assert len(cl) == len(le) == 50 and all(r.accepted and r.reason == "ok" for r in cl)  # used at once
    assert le[0].reason.startswith("held") or le[0].reason == "ok: confirmed later"  # held until 5 m later
    assert any(r.reason == "ok: confirmed later" for r in le)
    floor = FusionConfig().registration_sigma_floor_m ** 2
    assert cl[0].covariance == pytest.approx((0.5 + floor, 0.0, 0.5 + floor))
    # trajectory.csv shows one registration per row (the accepted classical one); finalize matches
    # each row with its source's record
    finalize_registrations(tmp_path / "trajectory.csv", graph.registrations)
    rows = [r for r in csv.DictReader((tmp_path / "trajectory.csv").open(newline="")) if r["reg_tried"] == "1"]
    assert len(rows) == 50 and all(r["reg_source"] == "classical" and r["reg_status"] == "ok" for r in rows)
    write_registrations(tmp_path / "registrations.csv", graph.registrations)
    out = list(csv.DictReader((tmp_path / "registrations.csv").open(newline="")))
    assert [r["source"] for r in out] == [r.source for r in graph.registrations]
    assert [r["accepted"] for r in out] == [str(int(r.accepted)) for r in graph.registrations]
    assert float(out[0]["x"]) == pytest.approx(graph.registrations[0].x) and float(out[0]["cov_xx"]) == pytest.approx(0.5 + floor)
    assert graph.stats()["unconfirmed_registrations"] == sum(r.reason.startswith("held") for r in le)  # the last few, never confirmed
