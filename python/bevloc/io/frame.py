"""The values a bag reader yields: one synchronised RGB-D frame and a GPS fix.

Frames: ``rgb``/``depth`` are in the colour camera's optical frame (x right, y down, z forward);
``T_base_cam`` maps camera-optical coordinates into the robot base frame (FLU);
``odom`` is ``T_odom_base`` as SE(2) ``[x, y, yaw]`` and ``odom_pose`` the full SE(3) matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GpsFix", "Frame"]


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class GpsFix:
    """A GNSS position (``sensor_msgs/NavSatFix``), possibly interpolated at an image stamp."""

    stamp: float  #: seconds
    latitude: float  #: WGS84 degrees, north positive
    longitude: float  #: WGS84 degrees, east positive
    altitude: float  #: metres above the WGS84 ellipsoid
    position_covariance: np.ndarray  #: (3, 3) float64 ENU covariance, m^2 (zeros when unknown)
    status: int  #: NavSatStatus: -1 no fix, 0 fix, 1 SBAS, 2 GBAS


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Frame:
    """One colour image with its depth, camera model, extrinsics, odometry and GPS."""

    stamp: float  #: seconds, the colour image's header stamp
    rgb: np.ndarray  #: (H, W, 3) uint8, RGB order
    depth: np.ndarray  #: (H, W) float32 metres, NaN = invalid (registered to ``rgb``)
    K: np.ndarray  #: (3, 3) float64 intrinsics of ``rgb``, pixels
    D: np.ndarray  #: (N,) float64 distortion coefficients (plumb_bob / rational_polynomial)
    T_base_cam: np.ndarray  #: (4, 4) float64, camera optical frame -> robot base frame
    odom: np.ndarray | None  #: (3,) float64 [x, y, yaw] = T_odom_base as SE(2); None without odometry
    odom_pose: np.ndarray | None  #: (4, 4) float64 full SE(3) T_odom_base; None without odometry
    odom_covariance: np.ndarray | None  #: (3, 3) covariance of (x, y, yaw), m^2/rad^2; None if absent
    gps: GpsFix | None  #: fix at ``stamp`` (interpolated); None when no fix lies within the window
    index: int  #: 0-based index of this frame among the frames the reader yielded
    depth_stamp: float = float("nan")  #: seconds, stamp of the depth image paired with ``rgb``
