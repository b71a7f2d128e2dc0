"""GTSAM fusion of odometry, registrations and GPS into the robot's world-frame trajectory.

``FusionGraph`` is the entry point: feed it frames (odometry, optional GPS) and the matcher's
registrations; read ``estimate()`` online (iSAM2) or ``smooth()`` for the batch result.

The settings (``FusionConfig``, the GPS schedule, the command-line options in ``args``) import
without gtsam; the graph and the initial-pose code load it on first use, so that building the
``bevloc`` command line stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

from .config import FusionConfig, IsamConfig, chi2_2dof_threshold
from .schedule import GpsModeSpec, GpsSchedule, RateLimiter, parse_gps_mode, parse_outages

__all__ = [
    "FusionConfig",
    "IsamConfig",
    "chi2_2dof_threshold",
    "FusionGraph",
    "RegistrationRecord",
    "InitialPose",
    "InitialPoseFinder",
    "WorldFix",
    "gps_to_world",
    "heading_from_track",
    "GpsModeSpec",
    "GpsSchedule",
    "RateLimiter",
    "parse_gps_mode",
    "parse_outages",
]

_LAZY = {
    "FusionGraph": ".graph",
    "RegistrationRecord": ".graph",
    "InitialPose": ".initial",
    "InitialPoseFinder": ".initial",
    "WorldFix": ".initial",
    "gps_to_world": ".initial",
    "heading_from_track": ".initial",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
