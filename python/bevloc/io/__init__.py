"""Reading and writing ROS bags: synchronised RGB-D frames, odometry, GPS and camera extrinsics.

``BagReader`` streams ``Frame`` values out of ROS1 ``.bag`` files and ROS2 bags (sqlite3 or
mcap); ``BagWriter`` writes the same messages (the synthetic world uses it).
"""

from __future__ import annotations

from .frame import Frame, GpsFix
from .reader import BagReader, CameraModel, ReaderStats
from .summary import BagSummary, bag_summary, read_gps, read_imu, read_odometry
from .tf import TfTree
from .topics import ResolvedTopics, TopicConfig, resolve_topics
from .tracks import GpsTrack, ImuTrack, OdometryTrack
from .writer import BagWriter

__all__ = [
    "BagReader",
    "BagSummary",
    "BagWriter",
    "CameraModel",
    "Frame",
    "GpsFix",
    "GpsTrack",
    "ImuTrack",
    "OdometryTrack",
    "ReaderStats",
    "ResolvedTopics",
    "TfTree",
    "TopicConfig",
    "bag_summary",
    "read_gps",
    "read_imu",
    "read_odometry",
    "resolve_topics",
]
