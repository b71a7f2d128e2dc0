"""``bevloc localize BAG --map MAP --out DIR --classical``: localize a bag in an aerial map."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="ROS1 .bag file or ROS2 bag folder")
    p.add_argument("--map", required=True, help="aerial map: GeoTIFF, or map_server YAML (with crs/crs_origin)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--classical", action="store_true", default=True,
                   help="RGB local-map registration (no model; the only mode until a trained model ships)")
    p.add_argument("--rgb-topic", help="colour image topic (Image or CompressedImage; default TartanDrive's)")
    p.add_argument("--depth-topic", help="depth topic registered to the colour image (32FC1 m, 16UC1 mm, compressedDepth)")
    p.add_argument("--camera-info-topic", help="CameraInfo of the colour image")
    p.add_argument("--odom-topic", help="nav_msgs/Odometry topic ('none': use the built-in RGB-D visual odometry)")
    p.add_argument("--gps-topic", help="sensor_msgs/NavSatFix topic")
    p.add_argument("--gt", help="ground-truth trajectory (TUM, map CRS) for the metrics summary")
    p.add_argument("--max-frames", type=int, help="stop after this many frames")
    p.add_argument("--volumes", type=int, default=4, help="correlation-volume pictures to write (default 4)")
    from ..fusion.args import add_arguments as fusion_args

    fusion_args(p)


def _odom_in_world(odom: np.ndarray, first_est: np.ndarray, first_odom: np.ndarray) -> np.ndarray:
    """Odometry (N, 3) re-expressed in the world frame, anchored at the first estimate."""
    dyaw = first_est[2] - first_odom[2]
    c, s = math.cos(dyaw), math.sin(dyaw)
    d = odom[:, :2] - first_odom[:2]
    xy = first_est[:2] + np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])
    return np.column_stack([xy, odom[:, 2] + dyaw])


def _check_explicit_topics(args: argparse.Namespace, reader) -> None:
    """A topic named on the command line must exist: no silent auto-detected substitute."""
    from ..errors import TopicNotFoundError
    from ..io.topics import format_topic_table

    given = {"image": args.rgb_topic, "depth": args.depth_topic, "camera_info": args.camera_info_topic,
             "odometry": None if args.odom_topic == "none" else args.odom_topic, "gps": args.gps_topic}
    for role, name in given.items():
        if name is not None and getattr(reader.topics, role) != name:
            raise TopicNotFoundError(
                f"{args.bag}: {role} topic {name!r} is not in the bag; its topics are:\n{format_topic_table(reader.topics.types)}"
            )


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..errors import ConfigError
    from ..eval.metrics import trajectory_errors
    from ..fusion.args import config_from_args
    from ..io import BagReader, TopicConfig
    from ..maps import load_map
    from .localizer import Localizer, LocalizerConfig
    from .outputs import TrajectoryWriter, read_tum, write_json_atomic, write_tum
    from .plots import plot_trajectory, plot_volume

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m = load_map(args.map)
    topics = TopicConfig().with_overrides(image=args.rgb_topic, depth=args.depth_topic, camera_info=args.camera_info_topic,
                                          odometry=args.odom_topic, gps=args.gps_topic)
    if args.odom_topic == "none":
        topics = dataclasses.replace(topics, odometry=None)
    cfg = LocalizerConfig(fusion=config_from_args(args, LocalizerConfig().fusion))
    reader = BagReader(args.bag, topics=topics)
    _check_explicit_topics(args, reader)
    loc = Localizer(cfg, m)
    writer = TrajectoryWriter(out)
    (out / "volumes").mkdir(exist_ok=True)
    odoms, est_rows, gps_xy, reg_xy, first = [], [], [], [], None
    every = None
    t0 = time.time()
    n = 0
    bar = tqdm(unit="frame", file=sys.stderr, desc="localize")
    try:
        for frame in reader.frames():
            if args.max_frames is not None and n >= args.max_frames:
                break
            n += 1
            r = loc.step(frame)
            bar.update(1)
            if frame.gps is not None and frame.gps.status >= 0:
                try:
                    gps_xy.append(m.latlon_to_world(frame.gps.latitude, frame.gps.longitude).reshape(-1)[:2])
                except Exception:  # noqa: BLE001 - a fix that does not project is just skipped
                    pass
            if r.estimate is None:
                continue
            e = r.estimate
            if first is None:
                first = (np.array([e.x, e.y, e.yaw]), np.asarray(r.odom, dtype=np.float64))
            odoms.append(r.odom)
            est_rows.append([e.stamp, e.x, e.y, e.yaw])
            writer.write(e, r.odom, r.registration, r.registration_status)
            if r.registration_status == "ok":
                reg_xy.append([r.registration.x, r.registration.y])
            if r.registration is not None and args.volumes > 0 and loc.matcher.last_volume is not None:
                every = every or 25
                k = len(loc.graph.registrations)
                if k % every == 1 and len(list((out / "volumes").glob("*.png"))) < args.volumes:
                    colour, weight = loc.bev.render()
                    plot_volume(out / "volumes" / f"reg_{k:05d}.png", colour, weight, loc.matcher.last_volume,
                                f"t = {e.stamp:.1f} s: {r.registration_status}")
            bar.set_postfix(fps=f"{n / max(1e-9, time.time() - t0):.1f}", reg=len(reg_xy))
    finally:
        bar.close()
        writer.close()
    elapsed = time.time() - t0
    if not est_rows:
        raise ConfigError(
            f"{args.bag}: no pose could be estimated ({n} frames read): the initial pose needs a GPS fix "
            "(check --gps-topic and --gps) and a heading (ENU odometry, --initial-yaw, or a GPS track)"
        )
    est = np.asarray(est_rows)
    (out / "trajectory.tum").replace(out / "trajectory_online.tum")
    smoothed = loc.smooth()
    final = np.array([[s.stamp, s.x, s.y, s.yaw] for s in smoothed])
    write_tum(out / "trajectory.tum", final)
    odom_w = _odom_in_world(np.asarray(odoms), *first)
    summary: dict = {
        "bag": str(args.bag), "map": str(args.map), "mode": "classical", "frames": n, "seconds": round(elapsed, 2),
        "frames_per_second": round(n / max(elapsed, 1e-9), 2), "reader": dataclasses.asdict(reader.stats) if dataclasses.is_dataclass(reader.stats) else {},
        "fusion": loc.graph.stats(), "topics": {k: getattr(reader.topics, k) for k in ("image", "depth", "camera_info", "odometry", "gps")},
    }
    tracks = {"odometry": odom_w[:, :2], "BEVLoc": final[:, 1:3]}
    if args.gt:
        gt = read_tum(args.gt)
        tracks = {"ground truth": gt[:, 1:3], **tracks}
        summary["metrics_vs_ground_truth"] = {
            "bevloc": trajectory_errors(final[:, 0], final[:, 1:], gt[:, 0], gt[:, [1, 2, 3]]),
            "bevloc_online": trajectory_errors(est[:, 0], est[:, 1:], gt[:, 0], gt[:, [1, 2, 3]]),
            "odometry": trajectory_errors(est[:, 0], odom_w, gt[:, 0], gt[:, [1, 2, 3]]),
        }
    elif gps_xy:
        g = np.asarray(gps_xy)
        tracks = {"GPS": g, **tracks}
    plot_trajectory(out / "trajectory.png", m, tracks, np.asarray(reg_xy) if reg_xy else None)
    write_json_atomic(out / "summary.json", summary)
    print(f"localized {n} frames in {elapsed:.1f} s ({summary['frames_per_second']} frames/s); wrote {out}/trajectory.tum, "
          f"trajectory.csv, trajectory.png, summary.json")
    if "metrics_vs_ground_truth" in summary:
        mt = summary["metrics_vs_ground_truth"]
        print(f"APE RMSE: BEVLoc {mt['bevloc']['ape_rmse']:.2f} m, odometry only {mt['odometry']['ape_rmse']:.2f} m")
    return 0
