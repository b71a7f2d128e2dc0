"""Write ROS1 ``.bag`` files or ROS2 bags (mcap or sqlite3) with the sensor messages bevloc reads.

A thin layer over rosbags' writers and typestores: each ``write_*`` call builds one standard
message (``sensor_msgs``, ``nav_msgs``, ``tf2_msgs``) from numpy values and appends it, stamped
with ``stamp`` both in its header and as the bag record time. The bag is written to a temporary
path beside the target and renamed into place on a clean close, so an interrupted run never
leaves a half-written bag under the final name.

Units and frames follow bevloc's conventions: seconds, metres, radians; ``T_parent_child`` 4x4
matrices (``p_parent = T @ p_child``); images are RGB ``uint8`` (H, W, 3); depth is ``float32``
metres with NaN for invalid pixels.

The bag itself (lifecycle, connections, ``write_message``, ``/tf_static``) is ``_bagfile.BagFile``,
the camera messages ``_writer_camera.CameraMessages``; this module adds the robot-state messages
(odometry, GNSS, IMU) and is the public face: ``BagWriter`` and ``stamp_to_time``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import InvalidValueError
from ._bagfile import check_matrix, cov9, stamp_to_time
from ._se3 import as_transform, matrix_to_quat
from ._writer_camera import CameraMessages

__all__ = ["BagWriter", "stamp_to_time"]


class BagWriter(CameraMessages):
    """Context manager writing one bag atomically.

    Args:
        path: target ``.bag`` file (ROS1) or bag directory (ROS2).
        ros2: write a ROS2 bag (Humble message definitions) instead of ROS1 (Noetic).
        compress_images: default of ``write_image(compressed=None)``: JPEG ``CompressedImage``.
        compression: ROS1 chunk compression, ``"none"``, ``"lz4"`` or ``"bz2"`` (ROS2: ``"none"``).
        storage: ROS2 storage plugin, ``"mcap"`` or ``"sqlite3"``.
        jpeg_quality: JPEG quality (0-100) of compressed colour images.
        overwrite: replace an existing bag at ``path`` on close (else refuse to start).
        chunk_threshold: ROS1 chunk size in bytes before compression (rosbags' default 1 MiB).
    """

    # ---------------------------------------------------------------- state
    def write_odometry(
        self,
        topic: str,
        stamp: float,
        T_odom_base: np.ndarray | Sequence[float],
        frame_id: str = "odom",
        child_frame_id: str = "base_link",
        twist: Sequence[float] | np.ndarray | None = None,
        covariance: np.ndarray | None = None,
        twist_covariance: np.ndarray | None = None,
    ) -> None:
        """``nav_msgs/Odometry``: pose of ``child_frame_id`` in ``frame_id``.

        ``T_odom_base``: (4, 4) rigid transform or SE(2) ``(x, y, yaw)``. ``twist``: (6,)
        ``[vx, vy, vz, wx, wy, wz]`` in the child frame; ``covariance``/``twist_covariance``: (6, 6)
        over (x, y, z, roll, pitch, yaw).
        """
        T = as_transform(T_odom_base, "T_odom_base")
        tw = np.zeros(6) if twist is None else check_matrix(np.ravel(twist), (6,), "twist")
        cov = np.zeros((6, 6)) if covariance is None else check_matrix(covariance, (6, 6), "covariance")
        tcov = np.zeros((6, 6)) if twist_covariance is None else check_matrix(twist_covariance, (6, 6), "twist_covariance")
        T_ = self._T
        q = matrix_to_quat(T[:3, :3])
        pose = T_["geometry_msgs/msg/Pose"](
            position=T_["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            orientation=T_["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        V3 = T_["geometry_msgs/msg/Vector3"]
        twist_msg = T_["geometry_msgs/msg/Twist"](linear=V3(x=tw[0], y=tw[1], z=tw[2]), angular=V3(x=tw[3], y=tw[4], z=tw[5]))
        msg = T_["nav_msgs/msg/Odometry"](
            header=self._header(topic, stamp, frame_id),
            child_frame_id=str(child_frame_id),
            pose=T_["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov.ravel()),
            twist=T_["geometry_msgs/msg/TwistWithCovariance"](twist=twist_msg, covariance=tcov.ravel()),
        )
        self.write_message(topic, "nav_msgs/msg/Odometry", msg, stamp)

    def write_navsat(
        self,
        topic: str,
        stamp: float,
        lat: float,
        lon: float,
        alt: float,
        covariance: np.ndarray | None = None,
        frame_id: str = "gps",
        status: int = 0,
    ) -> None:
        """``sensor_msgs/NavSatFix`` (WGS84 degrees, metres). ``covariance``: (3, 3) ENU m^2.

        ``status``: NavSatStatus (-1 no fix, 0 fix, 1 SBAS, 2 GBAS). Covariance type is
        KNOWN (3) when given, else UNKNOWN (0).
        """
        if not (np.isfinite(lat) and np.isfinite(lon) and np.isfinite(alt)):
            raise InvalidValueError(f"lat/lon/alt: expected finite values, got {lat}, {lon}, {alt}")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise InvalidValueError(f"lat/lon: out of range, got {lat}, {lon}")
        if int(status) not in (-1, 0, 1, 2):
            raise InvalidValueError(f"status: expected -1, 0, 1 or 2, got {status}")
        cov = np.zeros((3, 3)) if covariance is None else check_matrix(covariance, (3, 3), "covariance")
        T_ = self._T
        msg = T_["sensor_msgs/msg/NavSatFix"](
            header=self._header(topic, stamp, frame_id),
            status=T_["sensor_msgs/msg/NavSatStatus"](status=int(status), service=1),
            latitude=float(lat),
            longitude=float(lon),
            altitude=float(alt),
            position_covariance=cov.ravel(),
            position_covariance_type=0 if covariance is None else 3,
        )
        self.write_message(topic, "sensor_msgs/msg/NavSatFix", msg, stamp)

    def write_imu(
        self,
        topic: str,
        stamp: float,
        angular_velocity: Sequence[float] | np.ndarray,
        linear_acceleration: Sequence[float] | np.ndarray,
        orientation: Sequence[float] | np.ndarray | None = None,
        frame_id: str = "imu",
        angular_velocity_covariance: np.ndarray | None = None,
        linear_acceleration_covariance: np.ndarray | None = None,
        orientation_covariance: np.ndarray | None = None,
    ) -> None:
        """``sensor_msgs/Imu``: rad/s, m/s^2 in ``frame_id``; ``orientation`` (x, y, z, w) or None
        (then ``orientation_covariance[0] = -1`` as the message definition asks)."""
        w = check_matrix(np.ravel(angular_velocity), (3,), "angular_velocity")
        a = check_matrix(np.ravel(linear_acceleration), (3,), "linear_acceleration")
        T_ = self._T
        if orientation is None:
            q = np.array([0.0, 0.0, 0.0, 1.0])
            ocov = np.zeros(9)
            ocov[0] = -1.0
        else:
            q = check_matrix(np.ravel(orientation), (4,), "orientation")
            if np.linalg.norm(q) < 1e-12:
                raise InvalidValueError("orientation: expected a non-zero quaternion (x, y, z, w)")
            q = q / np.linalg.norm(q)
            ocov = cov9(orientation_covariance, "orientation_covariance")
        wcov = cov9(angular_velocity_covariance, "angular_velocity_covariance")
        acov = cov9(linear_acceleration_covariance, "linear_acceleration_covariance")
        V3 = T_["geometry_msgs/msg/Vector3"]
        msg = T_["sensor_msgs/msg/Imu"](
            header=self._header(topic, stamp, frame_id),
            orientation=T_["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=ocov,
            angular_velocity=V3(x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=wcov,
            linear_acceleration=V3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=acov,
        )
        self.write_message(topic, "sensor_msgs/msg/Imu", msg, stamp)
