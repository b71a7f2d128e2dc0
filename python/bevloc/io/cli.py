"""``bevloc inspect BAG``: what a bag holds and what ``BagReader`` would use from it."""

from __future__ import annotations

import argparse
import logging

import numpy as np

from .reader import BagReader
from .summary import bag_summary
from .topics import TopicConfig, format_topic_table

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", nargs="+", help="ROS1 .bag file(s) of one recording, or a ROS2 bag directory")
    for role in ("image", "camera_info", "depth", "odometry", "gps", "tf_static"):
        parser.add_argument(f"--{role.replace('_', '-')}", dest=role, default=None,
                            help=f"{role} topic (default: TartanDrive 2.0's, else auto-detected)")
    parser.add_argument("--base-frame", default=None, help="robot base frame id (default: base_link)")
    parser.add_argument("--lenient", action="store_true", help="summarise the intact part of a damaged bag")


def _fmt_matrix(M: np.ndarray, indent: str = "    ") -> str:
    return "\n".join(indent + " ".join(f"{v:12.6g}" for v in row) for row in M)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    bag = args.bag[0] if len(args.bag) == 1 else args.bag
    s = bag_summary(bag, lenient=args.lenient)
    print(f"bag:       {s.path}")
    print(f"storage:   {s.kind}")
    print(f"duration:  {s.duration:.3f} s  ({s.start:.9f} .. {s.end:.9f})")
    print(f"messages:  {s.message_count}")
    if s.damage:
        print(f"DAMAGED:   {s.damage}")
    print("topics:")
    print(format_topic_table({t: ty for t, (ty, _) in s.topics.items()}, {t: n for t, (_, n) in s.topics.items()}))
    overrides = {k: getattr(args, k) for k in ("image", "camera_info", "depth", "odometry", "gps", "tf_static")}
    cfg = TopicConfig().with_overrides(**overrides, **({"base_frame": args.base_frame} if args.base_frame else {}))
    with BagReader(bag, topics=cfg, lenient=args.lenient) as reader:
        r = reader.topics
        print("chosen topics:")
        for role in ("image", "camera_info", "depth", "odometry", "gps", "imu", "tf_static"):
            topic = getattr(r, role)
            tag = "  (auto-detected)" if role in r.auto else ""
            print(f"  {role:<12} {topic if topic else '-'}{tag}")
        cam = reader.camera
        if cam is not None:
            src = "P[:, :3] of the rectified image" if cam.from_projection else "K"
            print(f"intrinsics ({cam.width}x{cam.height}, frame {cam.frame_id}, from {src}):")
            print(_fmt_matrix(cam.K))
            print(f"  D = {np.array2string(cam.D, precision=6)}")
        print(f"T_base_cam ({cfg.base_frame} <- {reader.camera_frame}):")
        print(_fmt_matrix(reader.T_base_cam))
    return 0
