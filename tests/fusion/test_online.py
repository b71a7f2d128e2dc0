"""bevloc.fusion.online: the fixed-lag online solver against the unbounded iSAM2 (issue #18)."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from bevloc import errors
from bevloc.fusion import FusionConfig
from bevloc.fusion.graph import FusionGraph
from bevloc.fusion.initial import WorldFix
from bevloc.fusion.online import BLOCK_FRACTION
from bevloc.types import Registration, wrap_angle
from reference.fusion_sim import E0, N0, position_rmse, simulate_drive, simulate_registration

HZ = 10.0


def run(drive, lag: float | None, yaw: bool = True, keep: int | None = None, frames: range = range(0)):
    """The bench's loop (add_frame, the registration when due, estimate) with ``online_lag_s=lag``;
    registrations carry a yaw (and so a yaw factor) when ``yaw``, ~6 % are gross outliers.
    Returns the graph, the per-frame online estimates (N, 3 + 3 covariance diagonal) and, with
    ``keep``, (estimate of keyframe ``keep``, keys marginalised by then) read after each of
    ``frames`` (a deep key's marginal costs O(N) with the unbounded iSAM2: not every frame)."""
    rng = np.random.default_rng(3)
    graph = FusionGraph(FusionConfig(gps_mode="first", online_lag_s=lag))
    online, kept, n = [], [], 0
    for k, stamp in enumerate(drive.t):
        fix = WorldFix(float(stamp), drive.gt[k, :2] + rng.normal(0.0, 1.0, 2), np.eye(2)) if k == 0 else None
        graph.add_frame(stamp, drive.odom[k], gps=fix)
        if graph.registration_due(stamp):
            reg = simulate_registration(drive, k, rng, 1.5, n % 16 == 5)
            if yaw:
                reg = replace(reg, yaw=float(drive.gt[k, 2] + rng.normal(0.0, 0.03)), yaw_variance=0.03**2)
            graph.add_registration(reg)
            n += 1
        e = graph.estimate()
        online.append([e.x, e.y, e.yaw, *np.diag(e.covariance)])
        if keep is not None and k in frames:
            kept.append((graph.estimate(keep), graph._isam.n_marginalised))
    return graph, np.array(online), kept


@pytest.fixture(scope="module")
def two_minutes():
    """A 2-minute drive (two laps, 1201 keyframes) through the unbounded and the default lagged solver."""
    drive = simulate_drive(seed=4, duration=120.0, hz=HZ, laps=2)
    around = range(300, 420)  # keyframe 50 (5 s) leaves the default 30 s window at ~36 s
    return drive, run(drive, None, keep=50, frames=around), run(drive, FusionConfig().online_lag_s, keep=50, frames=around)


def _differences(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Largest position (m), yaw (rad) and relative covariance-diagonal differences of two runs."""
    dpos = float(np.max(np.hypot(*(a[:, :2] - b[:, :2]).T)))
    dyaw = float(np.max(np.abs(wrap_angle(a[:, 2] - b[:, 2]))))
    dcov = float(np.max(np.abs(a[:, 3:] / b[:, 3:] - 1.0)))
    return dpos, dyaw, dcov


def test_default_lag_agrees_with_the_unbounded_isam2(two_minutes):
    drive, (full, full_online, _), (lagged, lag_online, _) = two_minutes
    assert lagged.stats()["marginalised_keys"] >= 800  # the window really moved
    assert full.stats()["marginalised_keys"] == 0
    dpos, dyaw, dcov = _differences(lag_online, full_online)
    assert dpos < 1e-3 and dyaw < 1e-4 and dcov < 1e-3, (dpos, dyaw, dcov)
    # the same gate decisions, and an accurate track
    assert [r.accepted for r in lagged.registrations] == [r.accepted for r in full.registrations]
    assert position_rmse(lag_online[:, :2], drive.gt[:, :2]) < 1.5


def test_a_short_lag_stays_close():
    """10 s (100 keyframes) marginalises keys registrations still tie together: small differences."""
    drive = simulate_drive(seed=4, duration=60.0, hz=HZ)
    _, full, _ = run(drive, None)
    lagged, short, _ = run(drive, 10.0)
    assert lagged.stats()["marginalised_keys"] > 400
    dpos, dyaw, dcov = _differences(short, full)
    assert dpos < 0.05 and dyaw < 2e-3 and dcov < 0.01, (dpos, dyaw, dcov)


def test_batch_result_is_the_same(two_minutes):
    """smooth() solves every factor from the online estimate: the stored estimates of the keys that
    left the window are a start as good as the unbounded iSAM2's."""
    _, (full, _, _), (lagged, _, _) = two_minutes
    a = np.array([[e.x, e.y, e.yaw] for e in full.smooth(covariances=False)])
    b = np.array([[e.x, e.y, e.yaw] for e in lagged.smooth(covariances=False)])
    assert np.max(np.hypot(*(a[:, :2] - b[:, :2]).T)) < 1e-3
    assert np.max(np.abs(wrap_angle(a[:, 2] - b[:, 2]))) < 1e-4


def _vector(e) -> np.ndarray:
    return np.array([e.stamp, e.x, e.y, e.yaw, *e.covariance.ravel()])


def test_a_marginalised_key_keeps_its_last_estimate(two_minutes):
    drive, (full, _, full_kept), (lagged, _, kept) = two_minutes
    inside = [_vector(e) for e, n in kept if n <= 50]
    outside = [_vector(e) for e, n in kept if n > 50]
    assert len(inside) > 30 and len(outside) > 30
    last = lagged.estimate(50)
    assert last.stamp == drive.t[50]
    assert np.hypot(*(inside[0][1:3] - inside[-1][1:3])) > 1e-3  # it was smoothed while in the window ...
    assert all(np.array_equal(v, inside[-1]) for v in outside)  # ... and keeps its estimate of then since
    assert np.array_equal(_vector(last), inside[-1])
    assert np.all(np.linalg.eigvalsh(last.covariance) > 0.0)
    # the unbounded iSAM2 said the same of it then, and has smoothed it a little since (~80 s)
    np.testing.assert_allclose(_vector(full_kept[len(inside) - 1][0]), inside[-1], rtol=1e-9, atol=1e-6)
    now = full.estimate(50)
    assert np.hypot(last.x - now.x, last.y - now.y) < 0.25
    np.testing.assert_allclose(np.diag(last.covariance), np.diag(now.covariance), rtol=0.05)
    # the trajectory includes the keys outside the window
    traj = lagged.trajectory()
    assert traj.shape == (len(drive.t), 4)
    np.testing.assert_allclose(traj[50, 1:3], [last.x, last.y])


def test_the_window_stays_bounded_over_3000_frames():
    lag = FusionConfig().online_lag_s
    drive = simulate_drive(seed=8, duration=300.0, hz=HZ, laps=5)  # 3001 keyframes
    graph, online, _ = run(drive, lag, yaw=False)
    smoother = graph._isam
    most = int(round((1.0 + BLOCK_FRACTION) * lag * HZ)) + 2
    assert lag * HZ <= smoother.window_size() <= most
    assert smoother.n_marginalised == len(drive.t) - smoother.window_size()
    assert smoother.factor_count() < 3 * most  # odometry, registrations and the marginal of the keys that left
    assert graph.stats()["marginalised_keys"] == smoother.n_marginalised
    assert position_rmse(online[:, :2], drive.gt[:, :2]) < 1.5


def test_a_factor_on_a_key_that_left_the_window_is_kept_for_the_batch_pass_only():
    drive = simulate_drive(seed=2, duration=12.0, hz=HZ)
    graph = FusionGraph(FusionConfig(gps_mode="first", online_lag_s=5.0))
    for k, stamp in enumerate(drive.t):
        graph.add_frame(stamp, drive.odom[k], gps=WorldFix(stamp, drive.gt[k, :2], np.eye(2)) if k == 0 else None)
    assert graph._isam.n_marginalised > 10
    before = graph._all_factors.size()
    rec = graph.add_registration(Registration(float(drive.t[3]), *drive.gt[3, :2], 0.0, np.eye(2), None, 1.0, True))
    assert rec.accepted and rec.key == 3
    graph.estimate()
    assert graph.stats()["late_factors"] == 1
    assert graph._all_factors.size() == before + 1
    assert len(graph.smooth(covariances=False)) == len(drive.t)


def test_no_lag_is_the_plain_isam2():
    graph = FusionGraph(FusionConfig(gps_mode="first", online_lag_s=None))
    assert isinstance(graph._isam._solver, gtsam.ISAM2)
    graph.add_frame(0.0, np.zeros(3), gps=WorldFix(0.0, np.array([E0, N0]), np.eye(2)))
    assert graph.stats()["online_lag_s"] is None and graph.estimate() is not None


@pytest.mark.parametrize("lag", [0.0, -5.0, float("nan"), float("inf"), "30", True])
def test_lag_validation(lag):
    with pytest.raises(errors.ConfigError, match="online_lag_s"):
        FusionConfig(online_lag_s=lag)
