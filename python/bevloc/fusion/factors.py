"""GTSAM factors and noise models for the fusion graph, with the frame conversions they need.

gtsam's ``Pose2`` tangent space is the *body* frame: ``retract(xi) = pose * Expmap(xi)``, so a
Pose2 marginal covariance or a ``PriorFactorPose2`` sigma is about ``(forward, left, yaw)`` of the
robot, not ``(east, north, yaw)``. To first order a body perturbation ``(dv, dw)`` moves the
world position by ``R(yaw) dv`` and the heading by ``dw``, hence ``Sigma_world = A Sigma_body A^T``
with ``A = blockdiag(R(yaw), 1)`` (and the inverse for the other way).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..types import wrap_angle
from .config import FusionConfig

__all__ = [
    "as_covariance",
    "body_to_world_covariance",
    "world_to_body_covariance",
    "configured_odometry_covariance",
    "message_increment_covariance",
    "robust_noise",
    "position_factor",
    "yaw_factor",
]


def as_covariance(value: object, name: str, n: int) -> np.ndarray:
    """Validate an ``(n, n)`` covariance: finite, symmetric (to 1e-9 relative), positive semidefinite."""
    c = np.asarray(value, dtype=np.float64)
    if c.shape != (n, n):
        raise ShapeError(f"{name}: expected shape ({n}, {n}), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InvalidValueError(f"{name}: covariance has non-finite entries: {c.tolist()}")
    scale = max(1.0, float(np.abs(c).max()))
    if not np.allclose(c, c.T, atol=1e-9 * scale):
        raise InvalidValueError(f"{name}: covariance is not symmetric: {c.tolist()}")
    c = 0.5 * (c + c.T)
    if np.linalg.eigvalsh(c)[0] < -1e-9 * scale:
        raise InvalidValueError(f"{name}: covariance is not positive semidefinite: {c.tolist()}")
    return c


def _a_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_to_world_covariance(cov_body: np.ndarray, yaw: float) -> np.ndarray:
    """(3, 3) Pose2 covariance in gtsam's body tangent space -> world-aligned (x, y, yaw)."""
    a = _a_matrix(yaw)
    return a @ cov_body @ a.T


def world_to_body_covariance(cov_world: np.ndarray, yaw: float) -> np.ndarray:
    """(3, 3) world-aligned (x, y, yaw) covariance -> gtsam's body tangent space at heading ``yaw``."""
    a = _a_matrix(yaw)
    return a.T @ cov_world @ a


def configured_odometry_covariance(increment: gtsam.Pose2, config: FusionConfig) -> np.ndarray:
    """(3, 3) body-frame covariance of one odometry increment from the configured noise model.

    sigma_xy = floor + per_m * distance; sigma_yaw = floor + per_rad * |turn| + per_m * distance.
    """
    dist = math.hypot(increment.x(), increment.y())
    turn = abs(increment.theta())
    s_xy = config.odom_sigma_floor_m + config.odom_sigma_per_m * dist
    s_th = config.odom_sigma_floor_rad + config.odom_sigma_yaw_per_rad * turn + config.odom_sigma_yaw_per_m * dist
    return np.diag([s_xy**2, s_xy**2, s_th**2])


def message_increment_covariance(
    prev_cov: np.ndarray, cur_cov: np.ndarray, prev_yaw: float, config: FusionConfig
) -> np.ndarray | None:
    """Body-frame covariance of the increment between two odometry messages, or None.

    A nav_msgs/Odometry pose covariance is the *accumulated* uncertainty of the pose, expressed
    in the odometry (parent) frame. The increment's share is the growth ``cur - prev`` (clipped
    to be positive semidefinite), rotated into the body frame of the earlier pose, plus the
    configured floor. Drivers that publish a constant covariance give no growth: then None, and
    the caller falls back to the configured model.
    """
    growth = cur_cov - prev_cov
    growth = 0.5 * (growth + growth.T)
    w, v = np.linalg.eigh(growth)
    w = np.clip(w, 0.0, None)
    if w.max() <= 1e-12:
        return None
    growth = (v * w) @ v.T
    body = world_to_body_covariance(growth, prev_yaw)
    return body + np.diag([config.odom_sigma_floor_m**2] * 2 + [config.odom_sigma_floor_rad**2])


def robust_noise(cov: np.ndarray, kernel: str | None, param: float) -> gtsam.noiseModel.Base:
    """A Gaussian noise model with covariance ``cov``, wrapped in Huber/Cauchy when asked."""
    gaussian = gtsam.noiseModel.Gaussian.Covariance(np.ascontiguousarray(cov))
    if kernel is None:
        return gaussian
    if kernel == "huber":
        estimator = gtsam.noiseModel.mEstimator.Huber.Create(param)
    elif kernel == "cauchy":
        estimator = gtsam.noiseModel.mEstimator.Cauchy.Create(param)
    else:  # FusionConfig validates the name; this guards direct callers
        raise InvalidValueError(f"robust_kernel: expected 'huber', 'cauchy' or None, got {kernel!r}")
    return gtsam.noiseModel.Robust.Create(estimator, gaussian)


def position_factor(key: int, xy: np.ndarray, cov: np.ndarray, kernel: str | None = None, param: float = 1.0):
    """A world-frame position factor on a Pose2: error = t - z, with t the pose's world translation.

    ``gtsam.PoseTranslationPrior2D`` computes exactly that (its Jacobian is ``[R(yaw), 0]``, the
    chain rule through the body-frame retraction). ``PriorFactorPose2`` would be wrong here:
    its error is ``Logmap(z^-1 * pose)``, a *body-frame* residual, so a world covariance given
    to it would be applied along the robot's forward/left axes instead of east/north (and it
    would need a yaw measurement we do not have).
    """
    return gtsam.PoseTranslationPrior2D(key, np.asarray(xy, dtype=np.float64), robust_noise(cov, kernel, param))


def yaw_factor(key: int, yaw: float, sigma: float, kernel: str | None = None, param: float = 1.0) -> gtsam.CustomFactor:
    """A factor on the heading alone: error = wrap(theta - yaw), Jacobian ``[0, 0, 1]`` (rad)."""
    z = float(yaw)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        theta = values.atPose2(this.keys()[0]).theta()
        if jacobians is not None:
            jacobians[0] = np.array([[0.0, 0.0, 1.0]])
        return np.array([float(wrap_angle(theta - z))])

    noise = robust_noise(np.array([[sigma**2]]), kernel, param)
    return gtsam.CustomFactor(noise, [key], error)
