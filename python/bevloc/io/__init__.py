"""Reading and writing ROS bags: synchronised RGB-D frames, odometry, GPS and camera extrinsics.

``BagReader`` streams ``Frame`` values out of ROS1 ``.bag`` files and ROS2 bags (sqlite3 or
mcap); ``BagWriter`` writes the same messages (the synthetic world uses it).
"""

from __future__ import annotations

from .frame import Frame, GpsFix
from .writer import BagWriter

__all__ = ["BagWriter", "Frame", "GpsFix"]
