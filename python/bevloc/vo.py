"""RGB-D visual odometry for bags without an odometry topic (OpenCV: GFTT + LK + depth + PnP RANSAC).

Frame to frame: Shi-Tomasi corners of the previous image are lifted to 3-D with the previous
depth (camera optical frame, bilinear, away from depth edges), tracked into the current image
with pyramidal Lucas-Kanade (kept only when tracking back lands within ``fb_max_px``), and
``cv2.solvePnPRansac`` gives ``T_camcur_camprev``. (LK tracks are sub-pixel; ORB keypoints
matched across pyramid levels carry a level-dependent offset that biases the translation by
several per cent under forward motion, which is why ORB is not used.) The camera motion is moved into the robot base frame with
``T_base_cam`` and projected to SE(2) (``[dx, dy, dyaw]`` in the previous base frame, FLU).
When too few inliers survive, or the motion is implausible, the step falls back to a constant
velocity (the last good velocity times the time step) and is flagged, with a large covariance.

Depth must be registered to the colour image (same pixels), float32 metres, NaN where invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .errors import ConfigError, DtypeError, InvalidValueError, ShapeError
from .types import wrap_angle

__all__ = ["VoConfig", "VoStep", "RgbdOdometry", "se2_from_se3"]


@dataclass(frozen=True)
class VoConfig:
    """Settings of :class:`RgbdOdometry`."""

    n_features: int = 500  #: corners detected per image (cv2.goodFeaturesToTrack maxCorners)
    corner_quality: float = 0.01  #: corner response relative to the best one (qualityLevel)
    corner_min_distance_px: float = 7.0  #: minimum spacing of corners (px)
    lk_window_px: int = 15  #: Lucas-Kanade window side (px)
    lk_levels: int = 3  #: Lucas-Kanade pyramid levels above the image (large motions)
    lk_iterations: int = 30  #: Lucas-Kanade iterations per level at most (stops earlier below 0.01 px; OpenCV default)
    fb_max_px: float = 1.0  #: forward-backward tracking error above which a track is dropped (px)
    min_depth_m: float = 0.3  #: nearer depth is ignored (m)
    max_depth_m: float = 40.0  #: farther depth is ignored (m): too noisy for PnP
    max_depth_jump: float = 0.05  #: a keypoint whose 3x3 depth spread exceeds this fraction of its depth is ignored (edges)
    ransac_reprojection_px: float = 1.5  #: inlier threshold of the PnP RANSAC (px)
    ransac_iterations: int = 300  #: RANSAC iterations
    ransac_confidence: float = 0.999  #: RANSAC confidence
    min_inliers: int = 20  #: fewer PnP inliers than this: fall back to constant velocity
    max_speed_mps: float = 15.0  #: a faster motion is implausible for a ground robot: fall back (m/s)
    max_yaw_rate: float = 3.0  #: a faster turn is implausible: fall back (rad/s)
    sigma_per_m: float = 0.03  #: translation sigma of a good step per metre travelled (m/m)
    sigma_yaw_per_m: float = 0.005  #: yaw sigma of a good step per metre travelled (rad/m)
    sigma_floor_m: float = 0.01  #: translation sigma added to every good step (m)
    sigma_floor_rad: float = 0.003  #: yaw sigma added to every good step (rad)
    fallback_sigma_mps: float = 1.0  #: translation sigma of a fallback step per second (m/s)
    fallback_sigma_radps: float = 0.3  #: yaw sigma of a fallback step per second (rad/s)

    def __post_init__(self) -> None:
        for name in ("n_features", "ransac_iterations", "min_inliers"):
            if getattr(self, name) < 4:
                raise ConfigError(f"{name}: expected >= 4, got {getattr(self, name)!r}")
        if not 0.0 < self.corner_quality < 1.0:
            raise ConfigError(f"corner_quality: expected in (0, 1), got {self.corner_quality!r}")
        if self.lk_iterations < 1:
            raise ConfigError(f"lk_iterations: expected >= 1, got {self.lk_iterations!r}")
        if self.lk_window_px < 3 or self.lk_levels < 0:
            raise ConfigError(f"lk_window_px/lk_levels: expected >= 3 and >= 0, got {self.lk_window_px}, {self.lk_levels}")
        if not self.max_depth_jump > 0.0:
            raise ConfigError(f"max_depth_jump: expected > 0, got {self.max_depth_jump!r}")
        if not 0.0 <= self.min_depth_m < self.max_depth_m:
            raise ConfigError(f"min_depth_m/max_depth_m: expected 0 <= min < max, got {self.min_depth_m}, {self.max_depth_m}")
        for name in (
            "corner_min_distance_px", "fb_max_px", "ransac_reprojection_px", "max_speed_mps", "max_yaw_rate", "sigma_floor_m", "sigma_floor_rad",
            "fallback_sigma_mps", "fallback_sigma_radps",
        ):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name}: expected > 0, got {getattr(self, name)!r}")
        if not 0.0 < self.ransac_confidence < 1.0:
            raise ConfigError(f"ransac_confidence: expected in (0, 1), got {self.ransac_confidence!r}")


@dataclass(frozen=True)
class VoStep:
    """The odometry after one image."""

    stamp: float  #: s
    odom: np.ndarray  #: (3,) accumulated T_odom_base as ``[x, y, yaw]`` (m, rad); odom = first base pose
    increment: np.ndarray  #: (3,) motion since the previous image in its base frame ``[dx, dy, dyaw]``
    increment_covariance: np.ndarray  #: (3, 3) body-frame covariance of ``increment``
    n_matches: int  #: tracked corners (forward-backward consistent) that had a valid depth
    n_inliers: int  #: PnP RANSAC inliers
    fallback: bool  #: True when the step is a constant-velocity guess, not a measurement
    reason: str  #: "ok", "first frame", or why it fell back


def se2_from_se3(T: np.ndarray) -> np.ndarray:
    """``[x, y, yaw]`` of a 4x4 SE(3) transform: its translation's x, y and the yaw of its rotation."""
    return np.array([T[0, 3], T[1, 3], float(wrap_angle(math.atan2(T[1, 0], T[0, 0])))])


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2]))])


class RgbdOdometry:
    """Frame-to-frame RGB-D odometry of the robot base.

    ``K`` (3, 3) intrinsics (px); ``T_base_cam`` (4, 4) camera optical frame -> base frame;
    ``D`` optional distortion coefficients (OpenCV order) of the colour image.
    """

    def __init__(self, K: np.ndarray, T_base_cam: np.ndarray, config: VoConfig | None = None, D: np.ndarray | None = None):
        self.config = config or VoConfig()
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ShapeError(f"K: expected shape (3, 3), got {K.shape}")
        if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0):
            raise InvalidValueError(f"K: expected finite intrinsics with fx, fy > 0, got {K.tolist()}")
        T = np.asarray(T_base_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise ShapeError(f"T_base_cam: expected shape (4, 4), got {T.shape}")
        R = T[:3, :3]
        if not (np.all(np.isfinite(T)) and np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise InvalidValueError("T_base_cam: expected a rigid transform (orthonormal rotation, det +1)")
        self.K, self.T_base_cam, self.T_cam_base = K, T, np.linalg.inv(T)
        self.D = None if D is None else np.asarray(D, dtype=np.float64).ravel()
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # stamp, gray, usable depth
        self._odom = np.zeros(3)
        self._velocity = np.zeros(3)  # last good increment per second, body frame
        self.n_fallbacks = 0  #: steps that fell back to constant velocity

    def step(self, stamp: float, rgb: np.ndarray, depth: np.ndarray) -> VoStep:
        """Process one RGB-D frame: ``rgb`` (H, W, 3) uint8 RGB, ``depth`` (H, W) float32 m, NaN invalid."""
        stamp = float(stamp)
        gray, depth = self._check(rgb, depth)
        if self._prev is not None and not stamp > self._prev[0]:
            raise InvalidValueError(f"stamp: frames must come in increasing time order, got {stamp} after {self._prev[0]}")
        prev, self._prev = self._prev, (stamp, gray, self._usable_depth(depth))
        if prev is None:
            return VoStep(stamp, self._odom.copy(), np.zeros(3), np.zeros((3, 3)), 0, 0, False, "first frame")
        dt = stamp - prev[0]
        inc, n_matches, n_inliers, reason = self._measure(prev, gray, dt)
        cfg = self.config
        if inc is None:
            self.n_fallbacks += 1
            inc = self._velocity * dt
            s_xy, s_th = cfg.fallback_sigma_mps * dt, cfg.fallback_sigma_radps * dt
            fallback = True
        else:
            self._velocity = inc / dt
            dist = math.hypot(inc[0], inc[1])
            s_xy = cfg.sigma_floor_m + cfg.sigma_per_m * dist
            s_th = cfg.sigma_floor_rad + cfg.sigma_yaw_per_m * dist
            fallback = False
        self._odom = _compose(self._odom, inc)
        cov = np.diag([s_xy**2, s_xy**2, s_th**2])
        return VoStep(stamp, self._odom.copy(), inc, cov, n_matches, n_inliers, fallback, reason)

    def _check(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rgb, depth = np.asarray(rgb), np.asarray(depth)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ShapeError(f"rgb: expected shape (H, W, 3), got {rgb.shape}")
        if rgb.dtype != np.uint8:
            raise DtypeError(f"rgb: expected uint8, got {rgb.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise ShapeError(f"depth: expected shape {rgb.shape[:2]} (the rgb's (H, W)), got {depth.shape}")
        if depth.dtype != np.float32:
            raise DtypeError(f"depth: expected float32 metres, got {depth.dtype}")
        return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY), depth

    def _usable_depth(self, depth: np.ndarray) -> np.ndarray:
        """Depth with NaN wherever it is out of range or at a depth edge (3x3 spread too large)."""
        cfg = self.config
        d = np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)
        kernel = np.ones((3, 3), np.uint8)
        spread = cv2.dilate(d, kernel) - cv2.erode(d, kernel)  # an invalid neighbour gives a spread >= d
        ok = (d > cfg.min_depth_m) & (d < cfg.max_depth_m) & (spread <= cfg.max_depth_jump * d)
        return np.where(ok, d, np.nan).astype(np.float32)

    def _measure(self, prev, gray: np.ndarray, dt: float):
        """Increment ``[dx, dy, dyaw]`` from PnP, or None with the reason for falling back."""
        cfg = self.config
        _, prev_gray, prev_depth = prev
        corners = cv2.goodFeaturesToTrack(
            prev_gray, cfg.n_features, cfg.corner_quality, cfg.corner_min_distance_px,
            mask=np.isfinite(prev_depth).astype(np.uint8),
        )
        if corners is None or len(corners) < cfg.min_inliers:
            return None, 0, 0, "fallback: too few corners with depth"
        lk = dict(
            winSize=(cfg.lk_window_px, cfg.lk_window_px), maxLevel=cfg.lk_levels,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.lk_iterations, 0.01),
        )
        fwd, st_f, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, corners, None, **lk)
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, fwd, None, **lk)
        fb = np.linalg.norm((back - corners).reshape(-1, 2), axis=1)
        keep = (st_f.ravel() == 1) & (st_b.ravel() == 1) & (fb < cfg.fb_max_px)
        uv, img = corners.reshape(-1, 2)[keep], fwd.reshape(-1, 2)[keep].astype(np.float64)
        if len(uv) < cfg.min_inliers:
            return None, len(uv), 0, f"fallback: {len(uv)} consistent tracks < {cfg.min_inliers}"
        # bilinear depth; a NaN neighbour (edge, out of range) makes it NaN and drops the corner
        z = cv2.remap(prev_depth, uv[:, :1].astype(np.float32), uv[:, 1:].astype(np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan")).ravel().astype(np.float64)
        ok = np.isfinite(z)
        n = int(ok.sum())
        if n < cfg.min_inliers:
            return None, n, 0, f"fallback: {n} tracked corners with depth < {cfg.min_inliers}"
        uv = uv.astype(np.float64)
        if self.D is not None:  # undistorted normalised coordinates of the previous corners
            xy = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), self.K, self.D).reshape(-1, 2)
        else:
            xy = (uv[ok] - self.K[:2, 2]) / np.array([self.K[0, 0], self.K[1, 1]])
        obj = np.column_stack([xy * z[ok, None], z[ok]])  # previous camera optical frame, m
        img = img[ok]
        found, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj, img, self.K, self.D, iterationsCount=cfg.ransac_iterations,
            reprojectionError=cfg.ransac_reprojection_px, confidence=cfg.ransac_confidence,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        n_in = 0 if inliers is None else len(inliers)
        if not found or n_in < cfg.min_inliers:
            return None, n, n_in, f"fallback: {n_in} PnP inliers < {cfg.min_inliers}"
        T_cur_prev = np.eye(4)
        T_cur_prev[:3, :3] = cv2.Rodrigues(rvec)[0]
        T_cur_prev[:3, 3] = tvec.ravel()
        T_bprev_bcur = self.T_base_cam @ np.linalg.inv(T_cur_prev) @ self.T_cam_base
        inc = se2_from_se3(T_bprev_bcur)
        if math.hypot(inc[0], inc[1]) > cfg.max_speed_mps * dt or abs(inc[2]) > cfg.max_yaw_rate * dt:
            return None, n, n_in, "fallback: implausible motion"
        return inc, n, n_in, "ok"
