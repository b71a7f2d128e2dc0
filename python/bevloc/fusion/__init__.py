"""GTSAM fusion of odometry, registrations and GPS into the robot's world-frame trajectory.

``FusionGraph`` is the entry point: feed it frames (odometry, optional GPS) and the matcher's
registrations; read ``estimate()`` online (iSAM2) or ``smooth()`` for the batch result.
"""

from __future__ import annotations

from .config import FusionConfig, IsamConfig, chi2_2dof_threshold
from .graph import FusionGraph, RegistrationRecord
from .initial import InitialPose, InitialPoseFinder, WorldFix, gps_to_world, heading_from_track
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
