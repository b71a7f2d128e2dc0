"""Sensor models: the MultiSense S21 RGB-D camera, drifting odometry, GPS and an IMU.

Camera: TartanDrive's MultiSense S21 left rectified camera at its native 1024 x 544 has
fx = fy = 477.605 px, cx = 499.5, cy = 252.0 and fx * baseline = 100.15 px m (baseline
0.2097 m) — the defaults of the TartanDrive BEV-localization code's camera parameters
(``TartanDriveVehicle.grab_tartandrive_cam_params``, public on GitHub). Resizing the image to
``width x height`` scales each axis separately (as the paper resizes images and scales K).
Depth is stereo-like: disparity noise ``sigma_d`` px gives ``sigma_z = z^2 sigma_d / (f B)``
(growing with range squared), plus blob dropouts and the S21's usable 2.5-40 m range.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..types import wrap_angle
from .config import CameraConfig, GpsConfig, OdometryConfig
from .trajectory import Trajectory, rotation_zyx

__all__ = ["S21_NATIVE", "s21_intrinsics", "T_base_cam", "noisy_depth", "odometry", "gps_fixes", "imu"]

#: native S21 left camera: (width, height, fx, fy, cx, cy, fx * baseline)
S21_NATIVE = (1024, 544, 477.6049499511719, 477.6049499511719, 499.5, 252.0, 100.14994812011719)


def s21_intrinsics(width: int, height: int) -> np.ndarray:
    """K (3, 3) float64 of the S21 left camera resized to ``width x height`` (pixel centres at
    integers: u' = (u + 0.5) * s - 0.5)."""
    w0, h0, fx, fy, cx, cy, _ = S21_NATIVE
    sx, sy = width / w0, height / h0
    return np.array([[fx * sx, 0.0, (cx + 0.5) * sx - 0.5], [0.0, fy * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1.0]])


def T_base_cam(cfg: CameraConfig) -> np.ndarray:
    """Camera optical frame in base_link (4, 4): optical z forward, x right, y down, tilted
    ``pitch_deg`` down, at ``mount_xyz``."""
    R0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical -> FLU
    p = np.deg2rad(cfg.pitch_deg)
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    T = np.eye(4)
    T[:3, :3] = Ry @ R0
    T[:3, 3] = cfg.mount_xyz
    return T


def noisy_depth(rng: np.random.Generator, depth: np.ndarray, K: np.ndarray, cfg: CameraConfig) -> np.ndarray:
    """Stereo-like depth (H, W) float32 metres, NaN where invalid, from the rendered depth."""
    w0, _, _, _, _, _, fb_native = S21_NATIVE
    fb = fb_native * K[0, 0] / S21_NATIVE[2]  # f * B in the resized image's pixels
    sigma_d = cfg.disparity_noise_px * K[0, 0] / S21_NATIVE[2]
    z = depth.astype(np.float32, copy=True)
    z[~np.isfinite(z)] = np.nan
    disp = fb / z
    # smooth (SGM-like, correlated over a few pixels) + white disparity error
    h, w = z.shape
    low = cv2.resize(rng.standard_normal((h // 4 + 1, w // 4 + 1)).astype(np.float32), (w, h))
    disp = disp + sigma_d * (0.7 * low + 0.7 * rng.standard_normal((h, w)).astype(np.float32))
    out = fb / disp
    # dropouts: thresholded smooth noise covers ``dropout_fraction`` of the image
    blob = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 6.0)
    out[blob > np.quantile(blob, 1.0 - cfg.dropout_fraction)] = np.nan
    out[~((out >= cfg.depth_min) & (out <= cfg.depth_max))] = np.nan
    return out.astype(np.float32)


def odometry(rng: np.random.Generator, traj: Trajectory, cfg: OdometryConfig) -> np.ndarray:
    """Drifting SE(2) odometry T_odom_base as (T, 3) [x, y, yaw] at the trajectory's rate,
    starting at the origin with yaw 0 — or, when ``cfg.enu_aligned``, with the true initial heading
    plus a compass error — distance scaled by (1 + s), yaw rate biased (constant + random walk),
    white increment noise."""
    n = len(traj)
    dt = np.diff(traj.t)
    c, s = np.cos(traj.yaw[:-1]), np.sin(traj.yaw[:-1])
    d = np.diff(traj.xy, axis=0)
    fwd = c * d[:, 0] + s * d[:, 1]  # body-frame increments
    lat = -s * d[:, 0] + c * d[:, 1]
    dyaw = np.diff(traj.yaw)
    scale = 1.0 + rng.normal(0.0, cfg.scale_std)
    bias = np.deg2rad(rng.normal(0.0, cfg.yaw_rate_bias_std_deg))
    walk = np.cumsum(rng.normal(0.0, np.deg2rad(cfg.yaw_rate_bias_walk_deg) * np.sqrt(dt)))
    dyaw_m = dyaw + (bias + walk) * dt + rng.normal(0.0, np.deg2rad(cfg.yaw_noise_deg), n - 1)
    fwd_m = fwd * scale + rng.normal(0.0, cfg.distance_noise, n - 1)
    lat_m = lat * scale
    out = np.zeros((n, 3))
    if cfg.enu_aligned:
        out[0, 2] = traj.yaw[0] + np.deg2rad(rng.normal(0.0, cfg.heading_error_deg))
    for i in range(n - 1):
        x, y, th = out[i]
        out[i + 1] = (x + np.cos(th) * fwd_m[i] - np.sin(th) * lat_m[i],
                      y + np.sin(th) * fwd_m[i] + np.cos(th) * lat_m[i], th + dyaw_m[i])
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def gps_fixes(rng: np.random.Generator, traj: Trajectory, cfg: GpsConfig, crs: str,
              crs_origin: tuple[float, float], sim_rate: float) -> dict[str, np.ndarray]:
    """NavSatFix samples at ``cfg.rate``: keys ``t`` (s), ``lat``, ``lon`` (deg), ``alt`` (m),
    ``sigma`` (horizontal std, m). Outages (no fix published) are removed; ``outages`` holds their
    (start, end) times."""
    from pyproj import Transformer

    t = np.arange(0.0, traj.t[-1] + 1e-9, 1.0 / cfg.rate)
    xy = np.stack([np.interp(t, traj.t, traj.xy[:, k]) for k in range(2)], 1)
    z = np.interp(t, traj.t, traj.z)
    a = np.exp(-1.0 / (cfg.rate * cfg.tau))
    slow = np.zeros((len(t), 2))
    slow[0] = rng.normal(0.0, cfg.sigma_walk, 2)
    kick = rng.normal(0.0, cfg.sigma_walk * np.sqrt(1 - a * a), (len(t), 2))
    for i in range(1, len(t)):
        slow[i] = a * slow[i - 1] + kick[i]
    meas = xy + slow + rng.normal(0.0, cfg.sigma_white, (len(t), 2))
    alt = z + cfg.altitude_offset + rng.normal(0.0, cfg.sigma_alt, len(t))
    tr = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(meas[:, 0] + crs_origin[0], meas[:, 1] + crs_origin[1])
    keep = np.ones(len(t), bool)
    outages = []
    n_out = rng.poisson(cfg.outages_per_minute * traj.t[-1] / 60.0)
    for _ in range(n_out):
        t0 = rng.uniform(0.0, traj.t[-1])
        t1 = t0 + rng.uniform(*cfg.outage_duration)
        keep &= ~((t >= t0) & (t < t1))
        outages.append((t0, min(t1, traj.t[-1])))
    sigma = float(np.hypot(cfg.sigma_white, cfg.sigma_walk))
    return {"t": t[keep], "lat": np.asarray(lat)[keep], "lon": np.asarray(lon)[keep], "alt": alt[keep],
            "sigma": np.full(int(keep.sum()), sigma), "outages": np.asarray(outages).reshape(-1, 2)}


def imu(rng: np.random.Generator, traj: Trajectory, rate: float = 100.0) -> dict[str, np.ndarray]:
    """IMU samples in base_link at ``rate``: ``t``, ``gyro`` (K, 3) rad/s, ``accel`` (K, 3) m/s^2
    (specific force, gravity included), ``quat`` (K, 4) xyzw of R_world_base; consumer-grade
    noise (0.01 rad/s, 0.05 m/s^2) and small constant biases."""
    t = np.arange(0.0, traj.t[-1] + 1e-9, 1.0 / rate)
    yaw, pitch, roll = (np.interp(t, traj.t, a) for a in (traj.yaw, traj.pitch, traj.roll))
    pos = np.stack([np.interp(t, traj.t, traj.xy[:, 0]), np.interp(t, traj.t, traj.xy[:, 1]),
                    np.interp(t, traj.t, traj.z)], 1)
    R = rotation_zyx(yaw, pitch, roll)
    acc_w = np.gradient(np.gradient(pos, t, axis=0), t, axis=0) + np.array([0.0, 0.0, 9.80665])
    acc_b = np.einsum("kji,kj->ki", R, acc_w)
    dR = np.einsum("kji,kjl->kil", R[:-1], R[1:])  # R_k^T R_{k+1}
    gyro = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0], dR[:, 1, 0] - dR[:, 0, 1]], 1) * 0.5 * rate
    gyro = np.vstack([gyro, gyro[-1:]])
    gyro += rng.normal(0, 0.01, gyro.shape) + rng.normal(0, 0.002, 3)
    acc_b += rng.normal(0, 0.05, acc_b.shape) + rng.normal(0, 0.02, 3)
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(R).as_quat()  # xyzw
    return {"t": t, "gyro": gyro, "accel": acc_b, "quat": quat}
