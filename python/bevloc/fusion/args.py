"""Command-line options of the fusion, for ``bevloc localize`` and any other subcommand using it.

``add_arguments(parser)`` adds the options; ``config_from_args(args, base)`` applies the ones
given on top of ``base`` (e.g. the ``fusion`` section of ``--config``). Imports no gtsam.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from ..errors import ConfigError
from .config import FusionConfig
from .schedule import parse_gps_mode, parse_outages

__all__ = ["add_arguments", "config_from_args"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the fusion options (all default to None: "keep the configured value")."""
    g = parser.add_argument_group("fusion")
    g.add_argument("--gps", metavar="MODE", help="GPS fixes used: first | none | all | every:SECONDS (default every:10, the paper's)")
    g.add_argument("--gps-outage", metavar="A-B[,C-D]", help="GPS outage intervals, seconds since the first frame")
    g.add_argument("--initial-yaw", type=float, metavar="DEG", help="heading of the initial pose, degrees CCW from the map file's grid east")
    g.add_argument("--initial-position", metavar="E,N", help="position of the initial pose in the map file's CRS (metres; lon,lat degrees in a geographic CRS; default: the first GPS fix)")
    g.add_argument(
        "--odom-not-enu", action="store_true",
        help="the odometry frame is not ENU-aligned: take the initial heading from the GPS track, not the odometry yaw",
    )
    g.add_argument("--registration-rate", type=float, metavar="HZ", help="registrations per second (default 5, the paper's)")
    g.add_argument("--robust", choices=("huber", "cauchy", "none"), help="robust kernel on registrations (default huber)")


def config_from_args(args: argparse.Namespace, base: FusionConfig | None = None) -> FusionConfig:
    """``base`` with the options given on the command line applied (validated by FusionConfig)."""
    changes: dict = {}
    if getattr(args, "gps", None) is not None:
        parse_gps_mode(args.gps)
        changes["gps_mode"] = args.gps.strip().lower()
    if getattr(args, "gps_outage", None) is not None:
        changes["gps_outages"] = parse_outages(args.gps_outage)
    if getattr(args, "initial_position", None) is not None:
        try:
            e, n = (float(v) for v in args.initial_position.split(","))
        except ValueError:
            raise ConfigError(f"--initial-position: expected 'EASTING,NORTHING' in metres, got {args.initial_position!r}") from None
        changes["initial_position"] = (e, n)
    if getattr(args, "initial_yaw", None) is not None:
        changes["initial_yaw"] = math.radians(args.initial_yaw)
    if getattr(args, "odom_not_enu", False):
        changes["yaw_from_odometry"] = False
    if getattr(args, "registration_rate", None) is not None:
        changes["registration_rate_hz"] = args.registration_rate
    if getattr(args, "robust", None) is not None:
        changes["robust_kernel"] = None if args.robust == "none" else args.robust
    return dataclasses.replace(base or FusionConfig(), **changes)
