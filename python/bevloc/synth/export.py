"""Write a generated world to disk: the aerial map, one bag + TUM ground truth per trajectory,
and ``splits.json``.

Per trajectory ``<name>.bag`` (ROS1, lz4 chunks) or ``<name>/`` (ROS2 mcap) holds, on the
TartanDrive default topics of ``bevloc.io.topics.TopicConfig``: the left colour image as a JPEG
``CompressedImage`` and its ``CameraInfo`` (10 Hz), depth as ``16UC1`` millimetres (0 = invalid),
drifting ``nav_msgs/Odometry`` (50 Hz), ``NavSatFix`` (50 Hz with outages), optionally
``sensor_msgs/Imu`` (100 Hz), and ``/tf_static`` base_link -> camera optical frame.
``<name>.gt.tum`` is base_link in the map CRS at every image stamp
(``stamp x y z qx qy qz qw``, easting/northing/height in metres).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from .. import trajectory
from ..io.topics import TopicConfig
from ..io.writer import BagWriter
from ..maps import AerialMap, save_map
from .config import SynthConfig
from .sensors import T_base_cam, gps_fixes, imu, noisy_depth, odometry, s21_intrinsics
from .splits import PlannedTrajectory
from .world import World

__all__ = ["CAMERA_FRAME", "START_STAMP", "write_map", "write_trajectory", "write_ground_truth"]

CAMERA_FRAME = "multisense/left_camera_optical_frame"  #: frame id of the colour and depth images
START_STAMP = 1_690_000_000.0  #: ROS time of the first trajectory's start (July 2023), s


def write_map(world: World, scene, out_dir: Path) -> dict:
    """Render the map day orthographically over the whole world and save ``map.tif``,
    ``map.yaml`` and ``map.png``. Returns the map's description for ``splits.json``."""
    cfg = world.config
    res = cfg.gap.map_resolution
    n = int(round(world.size / res))
    rgb = scene.render_ortho(0.0, n * res, n, n, res)
    e0, n0 = cfg.world.crs_origin
    amap = AerialMap(image=rgb, resolution=res, top_left=(e0, n0 + n * res), crs=cfg.world.crs)
    save_map(amap, out_dir / "map.tif", out_dir / "map.yaml")
    return {"tif": "map.tif", "yaml": "map.yaml", "resolution": res, "size_px": [n, n],
            "crs": cfg.world.crs, "crs_origin": list(cfg.world.crs_origin),
            "naip_ground": world.ground.naip_source, "naip_map": world.map_day.naip_source,
            "domain_gap_strength": cfg.gap.strength}


def write_ground_truth(path: Path, stamps: np.ndarray, T_world_base: np.ndarray, crs_origin: tuple[float, float]) -> None:
    """TUM trajectory file (atomic): ``stamp x y z qx qy qz qw`` in the map CRS."""
    q = Rotation.from_matrix(T_world_base[:, :3, :3]).as_quat()  # x y z w
    T = T_world_base
    rows = np.column_stack([stamps, T[:, 0, 3] + crs_origin[0], T[:, 1, 3] + crs_origin[1], T[:, 2, 3], q])
    trajectory.write_tum(path, rows, "timestamp x y z qx qy qz qw (base_link in the map CRS)", stamp_digits=6, quaternion_digits=8)


@dataclass(frozen=True)
class TrajectoryOutput:
    bag: Path  #: the bag file or ROS2 folder
    tum: Path  #: ground truth
    frames: int  #: images written
    gps_outages: list  #: [(start, end)] seconds from the trajectory start


def write_trajectory(world: World, scene, plan: PlannedTrajectory, out_dir: Path, index: int,
                     on_frame: Callable[[], None] | None = None) -> TrajectoryOutput:
    """Render and write one trajectory's bag and ground truth; ``on_frame`` is called per image."""
    cfg: SynthConfig = world.config
    topics = TopicConfig()
    tr = plan.traj
    rng = np.random.default_rng([cfg.seed, 7, index])
    cam = cfg.camera
    K = s21_intrinsics(cam.width, cam.height)
    Tbc = T_base_cam(cam)
    t0 = START_STAMP + 3600.0 * index
    ratio = int(round(cfg.drive.sim_rate / cfg.drive.camera_rate))
    cam_idx = np.arange(0, len(tr), ratio)[: cfg.splits.frames_of(plan.split)]
    T_wb = tr.matrices()
    odom = odometry(rng, tr, cfg.odometry)
    gps = gps_fixes(rng, tr, cfg.gps, cfg.world.crs, cfg.world.crs_origin, cfg.drive.sim_rate)
    imu_s = imu(rng, tr) if cfg.gps.imu else None
    yaw_rate = np.gradient(tr.yaw, tr.t)
    sig2 = gps["sigma"] ** 2
    bag = out_dir / (plan.name if cfg.ros2 else f"{plan.name}.bag")
    odom_cov = np.diag([0.05, 0.05, 1e6, 1e6, 1e6, 0.01])  # x, y, z, roll, pitch, yaw (m^2, rad^2): SE(2)
    g_i = i_i = 0
    with BagWriter(bag, ros2=cfg.ros2, compression="none" if cfg.ros2 else "lz4",
                   jpeg_quality=cam.jpeg_quality, overwrite=True) as w:
        w.write_tf_static([(topics.base_frame, CAMERA_FRAME, Tbc)], stamp=t0)
        cam_set = set(cam_idx.tolist())
        for i in range(len(tr)):
            t = tr.t[i]
            t_next = tr.t[i + 1] if i + 1 < len(tr) else np.inf
            w.write_odometry(topics.odometry, t0 + t, odom[i], frame_id="odom", child_frame_id=topics.base_frame,
                             twist=[tr.speed[i], 0, 0, 0, 0, yaw_rate[i]], covariance=odom_cov)
            while g_i < len(gps["t"]) and gps["t"][g_i] < t_next:
                w.write_navsat(topics.gps, t0 + gps["t"][g_i], gps["lat"][g_i], gps["lon"][g_i], gps["alt"][g_i],
                               covariance=np.diag([sig2[g_i], sig2[g_i], cfg.gps.sigma_alt**2]), frame_id="gps")
                g_i += 1
            while imu_s is not None and i_i < len(imu_s["t"]) and imu_s["t"][i_i] < t_next:
                w.write_imu(topics.imu, t0 + imu_s["t"][i_i], imu_s["gyro"][i_i], imu_s["accel"][i_i],
                            orientation=imu_s["quat"][i_i], frame_id=topics.base_frame)
                i_i += 1
            if i in cam_set:
                rgb, depth = scene.render_camera(T_wb[i] @ Tbc, K, cam.width, cam.height, cam.max_range)
                stamp = t0 + t
                w.write_camera_info(topics.camera_info, stamp, K, cam.width, cam.height, CAMERA_FRAME)
                w.write_image(topics.image, stamp, rgb, CAMERA_FRAME, compressed=True)
                w.write_depth(topics.depth, stamp, noisy_depth(rng, depth, K, cam), CAMERA_FRAME, encoding="16UC1")
                if on_frame is not None:
                    on_frame()
    tum = out_dir / f"{plan.name}.gt.tum"
    write_ground_truth(tum, t0 + tr.t[cam_idx], T_wb[cam_idx], cfg.world.crs_origin)
    return TrajectoryOutput(bag, tum, len(cam_idx), gps["outages"].tolist())
