"""Small bags written with BagWriter for the io tests, with the ground truth they hold."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bevloc.io import BagWriter

K = np.array([[40.0, 0.0, 15.5], [0.0, 41.0, 11.5], [0.0, 0.0, 1.0]])
D = np.array([0.01, -0.02, 0.001, 0.0005, 0.003])
W, H = 32, 24
T0 = 1_700_000_000.0  #: first stamp, s

#: base -> mount -> camera link -> optical, so T_base_cam is a 3-transform chain
T_BASE_MOUNT = np.array([[1, 0, 0, 0.8], [0, 1, 0, 0.0], [0, 0, 1, 1.2], [0, 0, 0, 1.0]])
_c, _s = np.cos(0.2), np.sin(0.2)
T_MOUNT_LINK = np.array([[_c, 0, _s, 0.1], [0, 1, 0, 0.05], [-_s, 0, _c, 0.0], [0, 0, 0, 1.0]])
T_LINK_OPTICAL = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
T_BASE_CAM = T_BASE_MOUNT @ T_MOUNT_LINK @ T_LINK_OPTICAL

BACKENDS = {
    "ros1": dict(),
    "ros1-lz4": dict(compression="lz4"),
    "ros1-bz2": dict(compression="bz2"),
    "ros2-mcap": dict(ros2=True, storage="mcap"),
    "ros2-sqlite3": dict(ros2=True, storage="sqlite3"),
}


def bag_path(tmp: Path, backend: str, name: str = "test") -> Path:
    return tmp / (f"{name}.bag" if backend.startswith("ros1") else name)


@dataclass
class Truth:
    path: Path
    stamps: list[float] = field(default_factory=list)  #: colour stamps
    rgb: list[np.ndarray] = field(default_factory=list)
    depth: list[np.ndarray] = field(default_factory=list)
    depth_stamps: list[float] = field(default_factory=list)
    odom_stamps: list[float] = field(default_factory=list)
    odom: list[np.ndarray] = field(default_factory=list)  #: (x, y, yaw)
    gps_stamps: list[float] = field(default_factory=list)
    gps: list[tuple[float, float, float]] = field(default_factory=list)


def smooth_rgb(rng: np.random.Generator, h: int = H, w: int = W) -> np.ndarray:
    """A smooth random colour image (JPEG keeps it close)."""
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.empty((h, w, 3), np.uint8)
    for c in range(3):
        a, b, p = rng.uniform(0.1, 0.4, 3)
        out[..., c] = np.clip(128 + 100 * np.sin(a * xx + b * yy + 6 * p), 0, 255).astype(np.uint8)
    return out


def random_depth(rng: np.random.Generator, h: int = H, w: int = W, nan_frac: float = 0.1) -> np.ndarray:
    d = rng.uniform(0.5, 40.0, (h, w)).astype(np.float32)
    d[rng.random((h, w)) < nan_frac] = np.nan
    return d


def write_standard(
    path: Path,
    n: int = 8,
    *,
    writer_kw: dict | None = None,
    color: str = "rgb8",
    depth_encoding: str = "32FC1",
    depth_compressed: bool = False,
    depth_offset: float = 0.004,
    topics: dict[str, str] | None = None,
    seed: int = 0,
    size: tuple[int, int] = (H, W),
    tf: bool = True,
    gps: bool = True,
) -> Truth:
    """A 10 Hz bag: colour (``color``: raw encoding, 'jpeg' or 'png'), depth, camera info,
    50 Hz odometry, 5 Hz GPS and a 3-link /tf_static chain."""
    rng = np.random.default_rng(seed)
    tp = {"image": "/cam/image", "info": "/cam/camera_info", "depth": "/cam/depth", "odom": "/odom", "gps": "/gps/fix"}
    tp.update(topics or {})
    truth = Truth(path)
    h, w = size
    Ks = K.copy()
    with BagWriter(path, **(writer_kw or {})) as wr:
        if tf:
            wr.write_tf_static([("base_link", "mount", T_BASE_MOUNT), ("mount", "cam_link", T_MOUNT_LINK), ("cam_link", "cam_optical", T_LINK_OPTICAL)])
        k_odom = 0
        for i in range(n):
            t = T0 + 0.1 * i
            while k_odom <= 5 * i:  # 50 Hz up to and including t (yaw wraps through +-pi)
                to = T0 + 0.02 * k_odom
                pose = np.array([0.1 * k_odom, 0.1 * np.sin(k_odom * 0.05), 2.0 + 0.15 * k_odom])
                pose[2] = (pose[2] + np.pi) % (2 * np.pi) - np.pi
                cov = np.diag([0.01, 0.02, 0.03, 0.04, 0.05, 0.06]) * (1 + k_odom)
                wr.write_odometry(tp["odom"], to, pose, covariance=cov)
                truth.odom_stamps.append(to)
                truth.odom.append(pose)
                if gps and k_odom % 10 == 0:
                    fix = (40.44 + 1e-5 * k_odom, -79.94 + 2e-5 * k_odom, 300.0 + 0.01 * k_odom)
                    wr.write_navsat(tp["gps"], to, *fix, covariance=np.eye(3) * (1.5 + 0.01 * k_odom))
                    truth.gps_stamps.append(to)
                    truth.gps.append(fix)
                k_odom += 1
            rgb = smooth_rgb(rng, h, w)
            wr.write_camera_info(tp["info"], t, Ks, w, h, "cam_optical", D=D)
            if color in ("jpeg", "png"):
                wr.write_image(tp["image"], t, rgb, "cam_optical", compressed=True, format=color)
            else:
                wr.write_image(tp["image"], t, rgb, "cam_optical", compressed=False, encoding=color)
            depth = random_depth(rng, h, w)
            wr.write_depth(tp["depth"], t + depth_offset, depth, "cam_optical", encoding=depth_encoding, compressed=depth_compressed)
            truth.stamps.append(t)
            truth.rgb.append(rgb)
            truth.depth.append(depth)
            truth.depth_stamps.append(t + depth_offset)
    return truth
