"""A simulated drive for checking and timing the fusion without bags or a matcher (numpy + gtsam).

A curvy closed loop in a UTM-like world frame, odometry that drifts the way real odometry does
(a scale error and a yaw-rate bias, plus white noise), and registrations with a known covariance
and a share of gross outliers. Used by the tests and ``benchmarks/bench_fusion.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from bevloc.types import Registration, wrap_angle
from bevloc.fusion.config import FusionConfig
from bevloc.fusion.factors import configured_odometry_covariance

__all__ = ["SimulatedDrive", "simulate_drive", "simulate_registration", "dead_reckoning", "position_rmse"]

E0, N0 = 500_000.0, 4_400_000.0  #: world origin of the simulated loop (m, UTM-like)


@dataclass(frozen=True)
class SimulatedDrive:
    """Ground truth and odometry of one simulated drive."""

    t: np.ndarray  #: (N,) stamps, s
    gt: np.ndarray  #: (N, 3) world poses ``[x, y, yaw]`` (m, rad)
    odom: np.ndarray  #: (N, 3) odometry poses T_odom_base ``[x, y, yaw]`` (m, rad)


def _vec(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def simulate_drive(
    seed: int,
    duration: float = 60.0,
    hz: float = 10.0,
    scale_error: float = 0.03,
    yaw_rate_bias: float = 0.01,
    odom_yaw_offset: float = 0.0,
    noise_model: FusionConfig | None = None,
    laps: int = 1,
) -> SimulatedDrive:
    """``laps`` times around a loop of about 300 m, driven in ``duration`` s, sampled at ``hz``.

    Odometry increments are the true ones scaled by ``1 + scale_error``, turned by an extra
    ``yaw_rate_bias`` rad/s, with 1 cm and 2 mrad white noise per step. ``odom_yaw_offset``
    rotates the odometry frame against the world (0: ENU-aligned). With ``noise_model`` the
    odometry is unbiased instead and each increment is perturbed by exactly that config's
    odometry noise (for covariance consistency checks).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 1e-9, 1.0 / hz)
    s = 2.0 * np.pi * laps * t / duration
    x = E0 + 60.0 * np.cos(s) + 10.0 * np.cos(3.0 * s)
    y = N0 + 40.0 * np.sin(s) + 8.0 * np.sin(2.0 * s)
    yaw = np.arctan2(np.gradient(y, t), np.gradient(x, t))
    gt = np.stack([x, y, yaw], axis=1)
    odom = [gtsam.Pose2(3.0, -7.0, float(wrap_angle(yaw[0] + odom_yaw_offset)))]
    for k in range(1, len(t)):
        inc = gtsam.Pose2(*gt[k - 1]).between(gtsam.Pose2(*gt[k]))
        if noise_model is not None:
            measured = inc.retract(rng.multivariate_normal(np.zeros(3), configured_odometry_covariance(inc, noise_model)))
        else:
            d = np.array([inc.x(), inc.y()]) * (1.0 + scale_error) + rng.normal(0.0, 0.01, 2)
            measured = gtsam.Pose2(d[0], d[1], inc.theta() + yaw_rate_bias / hz + rng.normal(0.0, 0.002))
        odom.append(odom[-1].compose(measured))
    return SimulatedDrive(t, gt, np.array([_vec(p) for p in odom]))


def simulate_registration(
    drive: SimulatedDrive, k: int, rng: np.random.Generator, sigma: float, outlier: bool = False
) -> Registration:
    """A registration of frame ``k``: the truth plus N(0, sigma^2) per axis, or 25-60 m off if ``outlier``."""
    if outlier:
        a = rng.uniform(-np.pi, np.pi)
        z = drive.gt[k, :2] + rng.uniform(25.0, 60.0) * np.array([np.cos(a), np.sin(a)])
    else:
        z = drive.gt[k, :2] + rng.normal(0.0, sigma, 2)
    return Registration(float(drive.t[k]), float(z[0]), float(z[1]), 0.0, np.eye(2) * sigma**2, None, 1.0, True, "ok")


def dead_reckoning(drive: SimulatedDrive, p0: np.ndarray) -> np.ndarray:
    """(N, 2) world positions from P0 ``[x, y, yaw]`` composed with the odometry increments."""
    start, base = gtsam.Pose2(*p0), gtsam.Pose2(*drive.odom[0])
    out = np.empty((len(drive.odom), 2))
    for k, o in enumerate(drive.odom):
        p = start.compose(base.between(gtsam.Pose2(*o)))
        out[k] = (p.x(), p.y())
    return out


def position_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root mean square of the distances between matching rows of two (N, 2) position arrays (m)."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(a)[:, :2] - np.asarray(b)[:, :2]) ** 2, axis=1))))
