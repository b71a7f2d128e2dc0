"""GTSAM fusion of odometry, registrations and GPS into the robot's world-frame trajectory.

``FusionGraph`` is the entry point: feed it frames (odometry, optional GPS) and the matcher's
registrations; read ``estimate()`` online (iSAM2 over a fixed lag) or ``smooth()`` for the batch result.

The package exports the settings (``FusionConfig``, the GPS schedule), which import without gtsam,
so that building the ``bevloc`` command line (``fusion.args``) stays fast. The graph and the
initial-pose code load gtsam and are imported from their modules: ``bevloc.fusion.graph``
(``FusionGraph``, ``RegistrationRecord``) and ``bevloc.fusion.initial`` (``InitialPose``,
``InitialPoseFinder``, ``WorldFix``, ``gps_to_world``, ``heading_from_track``).
"""

from __future__ import annotations

from .config import FusionConfig, IsamConfig, chi2_2dof_threshold
from .schedule import GpsModeSpec, GpsSchedule, RateLimiter, parse_gps_mode, parse_outages

__all__ = [
    "FusionConfig",
    "IsamConfig",
    "chi2_2dof_threshold",
    "GpsModeSpec",
    "GpsSchedule",
    "RateLimiter",
    "parse_gps_mode",
    "parse_outages",
]
