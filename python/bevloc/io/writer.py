"""Write ROS1 ``.bag`` files or ROS2 bags (mcap or sqlite3) with the sensor messages bevloc reads.

A thin layer over rosbags' writers and typestores: each ``write_*`` call builds one standard
message (``sensor_msgs``, ``nav_msgs``, ``tf2_msgs``) from numpy values and appends it, stamped
with ``stamp`` both in its header and as the bag record time. The bag is written to a temporary
path beside the target and renamed into place on a clean close, so an interrupted run never
leaves a half-written bag under the final name.

Units and frames follow bevloc's conventions: seconds, metres, radians; ``T_parent_child`` 4x4
matrices (``p_parent = T @ p_child``); images are RGB ``uint8`` (H, W, 3); depth is ``float32``
metres with NaN for invalid pixels.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Sequence

import cv2
import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..errors import BagError, ConfigError, DtypeError, InvalidValueError, ShapeError
from ._se3 import as_transform, matrix_to_quat
from .encodings import encode_compressed_depth, encode_disparity, encode_image

__all__ = ["BagWriter", "stamp_to_time"]

#: ROS1 message definition of tf2_msgs/TFMessage (absent from rosbags' Noetic store).
_TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms"

_FOREVER = QosTime(sec=2147483647, nsec=4294967295)
#: QoS that ``ros2 bag record`` stores for a latched (transient-local) topic such as /tf_static.
_LATCHED_QOS = Qos(
    history=QosHistory.KEEP_LAST,
    depth=1,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.TRANSIENT_LOCAL,
    deadline=_FOREVER,
    lifespan=_FOREVER,
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=_FOREVER,
    avoid_ros_namespace_conventions=False,
)

_COMPRESSIONS = ("none", "lz4", "bz2")


def stamp_to_time(stamp: float) -> tuple[int, int]:
    """Split a stamp in seconds into ``(sec, nanosec)`` without float rounding at 1e18 ns."""
    if not np.isfinite(stamp) or stamp < 0:
        raise InvalidValueError(f"stamp: expected finite seconds >= 0, got {stamp!r}")
    sec = int(np.floor(stamp))
    nsec = int(round((stamp - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return sec, nsec


def _matrix(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    m = np.asarray(a, dtype=np.float64)
    if m.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InvalidValueError(f"{name}: contains NaN/inf")
    return m


def _cov9(a: Any, name: str) -> np.ndarray:
    """A (3, 3) covariance as the 9 row-major values of a message (zeros when None)."""
    return np.zeros(9) if a is None else _matrix(a, (3, 3), name).ravel()


class BagWriter:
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

    def __init__(
        self,
        path: str | os.PathLike[str],
        ros2: bool = False,
        compress_images: bool = True,
        *,
        compression: Literal["none", "lz4", "bz2"] = "none",
        storage: Literal["mcap", "sqlite3"] = "mcap",
        jpeg_quality: int = 90,
        overwrite: bool = False,
        chunk_threshold: int = 1 << 20,
    ) -> None:
        self.path = Path(path)
        self.ros2 = bool(ros2)
        self.compress_images = bool(compress_images)
        if compression not in _COMPRESSIONS:
            raise ConfigError(f"compression: expected one of {_COMPRESSIONS}, got {compression!r}")
        if self.ros2 and compression != "none":
            raise ConfigError(f"compression: ROS2 bags are written uncompressed, got {compression!r}")
        if storage not in ("mcap", "sqlite3"):
            raise ConfigError(f"storage: expected 'mcap' or 'sqlite3', got {storage!r}")
        if not 0 <= int(jpeg_quality) <= 100:
            raise ConfigError(f"jpeg_quality: expected 0..100, got {jpeg_quality!r}")
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path}: already exists (pass overwrite=True to replace it)")
        if int(chunk_threshold) < 1:
            raise ConfigError(f"chunk_threshold: expected >= 1 byte, got {chunk_threshold!r}")
        self.chunk_threshold = int(chunk_threshold)
        self.compression = compression
        self.storage = storage
        self.jpeg_quality = int(jpeg_quality)
        self.typestore = get_typestore(Stores.ROS2_HUMBLE if self.ros2 else Stores.ROS1_NOETIC)
        if "tf2_msgs/msg/TFMessage" not in self.typestore.types:
            self.typestore.register(get_types_from_msg(_TF_MESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
        self._T = self.typestore.types
        self._writer: Writer1 | Writer2 | None = None
        self._tmpdir: Path | None = None
        self._tmp: Path | None = None
        self._connections: dict[str, tuple[Any, str]] = {}
        self._seq: dict[str, int] = {}
        self._deferred: list[tuple[str, list[tuple[str, str, np.ndarray]]]] = []
        self.counts: dict[str, int] = {}  #: messages written per topic

    # ---------------------------------------------------------------- lifecycle
    def open(self) -> "BagWriter":
        """Create the temporary bag (called by ``__enter__``)."""
        if self._writer is not None:
            raise BagError(f"{self.path}: writer already open")
        parent = self.path.parent if str(self.path.parent) else Path(".")
        parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=parent))
        self._tmp = self._tmpdir / self.path.name
        if self.ros2:
            plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer2(self._tmp, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
        else:
            self._writer = Writer1(self._tmp)
            self._writer.chunk_threshold = self.chunk_threshold
            if self.compression != "none":
                self._writer.set_compression(Writer1.CompressionFormat[self.compression.upper()])
        self._writer.open()
        return self

    def close(self) -> Path:
        """Finish the bag and move it to ``path``; returns the final path."""
        if self._writer is None or self._tmp is None or self._tmpdir is None:
            raise BagError(f"{self.path}: writer is not open")
        if self._deferred:
            self._flush_tf(0.0)
        writer, self._writer = self._writer, None
        try:
            writer.close()
            if self.path.is_dir():
                shutil.rmtree(self.path)
            os.replace(self._tmp, self.path)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = self._tmp = None
        return self.path

    def abort(self) -> None:
        """Drop the temporary bag; ``path`` is left untouched."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # noqa: BLE001 - the temp dir is removed below either way
                pass
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._tmpdir = self._tmp = None

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # ---------------------------------------------------------------- generic
    def _time(self, stamp: float) -> Any:
        sec, nsec = stamp_to_time(float(stamp))
        return self._T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)

    def _header(self, topic: str, stamp: float, frame_id: str) -> Any:
        Header = self._T["std_msgs/msg/Header"]
        if self.ros2:
            return Header(stamp=self._time(stamp), frame_id=str(frame_id))
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        return Header(seq=seq, stamp=self._time(stamp), frame_id=str(frame_id))

    def write_message(
        self, topic: str, msgtype: str, msg: Any, stamp: float, latched: bool = False, record_time: float | None = None
    ) -> None:
        """Serialize and append any typestore message (``msgtype`` like ``sensor_msgs/msg/Imu``).

        ``record_time``: bag record time (s) when it differs from ``stamp`` (a message that
        reached the recorder late).
        """
        if self._writer is None:
            raise BagError(f"{self.path}: writer is not open (use it as a context manager)")
        if self._deferred:
            self._flush_tf(float(stamp))
        if not topic.startswith("/"):
            raise ConfigError(f"topic: expected an absolute name starting with '/', got {topic!r}")
        conn = self._connections.get(topic)
        if conn is None:
            if self.ros2:
                qos = [_LATCHED_QOS] if latched else []
                c = self._writer.add_connection(topic, msgtype, typestore=self.typestore, offered_qos_profiles=qos)
            else:
                c = self._writer.add_connection(
                    topic, msgtype, typestore=self.typestore, callerid="/bevloc", latching=1 if latched else None
                )
            conn = self._connections[topic] = (c, msgtype)
        elif conn[1] != msgtype:
            raise BagError(f"topic {topic}: already written with type {conn[1]}, cannot add {msgtype}")
        if self.ros2:
            raw = self.typestore.serialize_cdr(msg, msgtype)
        else:
            raw = self.typestore.serialize_ros1(msg, msgtype)
        sec, nsec = stamp_to_time(float(stamp if record_time is None else record_time))
        self._writer.write(conn[0], sec * 1_000_000_000 + nsec, raw)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # ---------------------------------------------------------------- camera
    def write_camera_info(
        self,
        topic: str,
        stamp: float,
        K: np.ndarray,
        width: int,
        height: int,
        frame_id: str,
        D: Sequence[float] | np.ndarray | None = None,
        P: np.ndarray | None = None,
    ) -> None:
        """``sensor_msgs/CameraInfo``: K (3, 3), optional D (plumb_bob, 5 or 8), P (3, 4); R = I."""
        K = _matrix(K, (3, 3), "K")
        Dv = np.zeros(5) if D is None else np.asarray(D, dtype=np.float64).ravel()
        if not np.all(np.isfinite(Dv)):
            raise InvalidValueError("D: contains NaN/inf")
        Pm = np.hstack([K, np.zeros((3, 1))]) if P is None else _matrix(P, (3, 4), "P")
        if int(width) <= 0 or int(height) <= 0:
            raise InvalidValueError(f"width/height: expected positive, got {width}x{height}")
        model = "rational_polynomial" if Dv.size == 8 else "plumb_bob"
        fields = {"D": Dv, "K": K.ravel(), "R": np.eye(3).ravel(), "P": Pm.ravel()}
        if self.ros2:
            fields = {k.lower(): v for k, v in fields.items()}
        Roi = self._T["sensor_msgs/msg/RegionOfInterest"]
        msg = self._T["sensor_msgs/msg/CameraInfo"](
            header=self._header(topic, stamp, frame_id),
            height=int(height),
            width=int(width),
            distortion_model=model,
            binning_x=0,
            binning_y=0,
            roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            **fields,
        )
        self.write_message(topic, "sensor_msgs/msg/CameraInfo", msg, stamp)

    def write_image(
        self,
        topic: str,
        stamp: float,
        rgb: np.ndarray,
        frame_id: str,
        compressed: bool | None = None,
        *,
        encoding: str = "rgb8",
        format: Literal["jpeg", "png"] = "jpeg",
    ) -> None:
        """Colour image from ``rgb`` (H, W, 3) uint8 in RGB order.

        Compressed (``compressed=True``, or ``None`` with ``compress_images``): a
        ``CompressedImage`` in ``format`` (JPEG or lossless PNG). Otherwise a ``sensor_msgs/Image``
        in ``encoding``: rgb8, bgr8, rgba8 (alpha 255), bgra8 or mono8 (ITU-R 601 luma).
        """
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8:
            raise DtypeError(f"rgb: expected uint8, got {rgb.dtype}")
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
            raise ShapeError(f"rgb: expected shape (H, W, 3), got {rgb.shape}")
        use_compressed = self.compress_images if compressed is None else bool(compressed)
        header = self._header(topic, stamp, frame_id)
        if use_compressed:
            if format not in ("jpeg", "png"):
                raise ConfigError(f"format: expected 'jpeg' or 'png', got {format!r}")
            ext = ".jpg" if format == "jpeg" else ".png"
            params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality] if format == "jpeg" else []
            ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
            if not ok:
                raise BagError(f"topic {topic}: OpenCV failed to encode a {format} image")
            msg = self._T["sensor_msgs/msg/CompressedImage"](
                header=header, format=f"rgb8; {format} compressed bgr8", data=buf.ravel()
            )
            self.write_message(topic, "sensor_msgs/msg/CompressedImage", msg, stamp)
            return
        data, step, channels = encode_image(rgb, encoding)
        self.write_image_raw(topic, stamp, data, rgb.shape[0], rgb.shape[1], encoding, step, frame_id, header=header)

    def write_image_raw(
        self,
        topic: str,
        stamp: float,
        data: bytes | np.ndarray,
        height: int,
        width: int,
        encoding: str,
        step: int,
        frame_id: str,
        is_bigendian: bool = False,
        header: Any = None,
        record_time: float | None = None,
    ) -> None:
        """A ``sensor_msgs/Image`` from already-laid-out bytes (any encoding, padding, endianness)."""
        buf = np.frombuffer(bytes(data) if not isinstance(data, np.ndarray) else data.tobytes(), dtype=np.uint8)
        if buf.size < int(step) * int(height):
            raise ShapeError(f"data: expected at least step*height = {int(step) * int(height)} bytes, got {buf.size}")
        msg = self._T["sensor_msgs/msg/Image"](
            header=header if header is not None else self._header(topic, stamp, frame_id),
            height=int(height),
            width=int(width),
            encoding=str(encoding),
            is_bigendian=1 if is_bigendian else 0,
            step=int(step),
            data=buf,
        )
        self.write_message(topic, "sensor_msgs/msg/Image", msg, stamp, record_time=record_time)

    def write_depth(
        self,
        topic: str,
        stamp: float,
        depth_m: np.ndarray,
        frame_id: str,
        encoding: Literal["16UC1", "32FC1"] = "16UC1",
        compressed: bool = False,
    ) -> None:
        """Depth image from ``depth_m`` (H, W) float32 metres, NaN = invalid.

        ``16UC1``: millimetres, rounded, NaN and non-positive -> 0, clipped to 65535.
        ``32FC1``: metres, NaN kept. ``compressed=True`` writes image_transport's
        ``compressedDepth`` PNG (lossless for 16UC1; inverse-depth quantised for 32FC1).
        """
        d = np.asarray(depth_m)
        if d.dtype != np.float32:
            raise DtypeError(f"depth_m: expected float32, got {d.dtype}")
        if d.ndim != 2 or d.size == 0:
            raise ShapeError(f"depth_m: expected shape (H, W), got {d.shape}")
        if encoding not in ("16UC1", "32FC1"):
            raise ConfigError(f"encoding: expected '16UC1' or '32FC1', got {encoding!r}")
        header = self._header(topic, stamp, frame_id)
        if compressed:
            fmt, data = encode_compressed_depth(d, encoding, ros2=self.ros2)
            msg = self._T["sensor_msgs/msg/CompressedImage"](header=header, format=fmt, data=data)
            self.write_message(topic, "sensor_msgs/msg/CompressedImage", msg, stamp)
            return
        data, step, _ = encode_image(d, encoding)
        self.write_image_raw(topic, stamp, data, d.shape[0], d.shape[1], encoding, step, frame_id, header=header)

    def write_disparity(
        self,
        topic: str,
        stamp: float,
        depth_m: np.ndarray,
        frame_id: str,
        f: float,
        baseline: float,
    ) -> None:
        """``stereo_msgs/DisparityImage`` (32FC1 disparity px = f * baseline / depth; -1 invalid)
        of ``depth_m`` (H, W) float32 metres, ``f`` the focal length (px), ``baseline`` (m)."""
        d = np.asarray(depth_m)
        if d.dtype != np.float32:
            raise DtypeError(f"depth_m: expected float32, got {d.dtype}")
        if d.ndim != 2 or d.size == 0:
            raise ShapeError(f"depth_m: expected shape (H, W), got {d.shape}")
        if not (np.isfinite(f) and np.isfinite(baseline) and f > 0 and baseline > 0):
            raise InvalidValueError(f"f/baseline: expected positive, got {f}, {baseline}")
        disp = encode_disparity(d, float(f), float(baseline))
        h, w = d.shape
        T_ = self._T
        header = self._header(topic, stamp, frame_id)
        image = T_["sensor_msgs/msg/Image"](
            header=header, height=h, width=w, encoding="32FC1", is_bigendian=0, step=4 * w,
            data=np.frombuffer(disp.astype("<f4").tobytes(), np.uint8),
        )
        valid = disp[disp > 0]
        roi = T_["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=h, width=w, do_rectify=False)
        fields = {"t" if self.ros2 else "T": float(baseline)}
        msg = T_["stereo_msgs/msg/DisparityImage"](
            header=header, image=image, f=float(f), valid_window=roi,
            min_disparity=0.0, max_disparity=float(valid.max()) if valid.size else 0.0, delta_d=0.0, **fields,
        )
        self.write_message(topic, "stereo_msgs/msg/DisparityImage", msg, stamp)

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
        tw = np.zeros(6) if twist is None else _matrix(np.ravel(twist), (6,), "twist")
        cov = np.zeros((6, 6)) if covariance is None else _matrix(covariance, (6, 6), "covariance")
        tcov = np.zeros((6, 6)) if twist_covariance is None else _matrix(twist_covariance, (6, 6), "twist_covariance")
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
        cov = np.zeros((3, 3)) if covariance is None else _matrix(covariance, (3, 3), "covariance")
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
        w = _matrix(np.ravel(angular_velocity), (3,), "angular_velocity")
        a = _matrix(np.ravel(linear_acceleration), (3,), "linear_acceleration")
        T_ = self._T
        if orientation is None:
            q = np.array([0.0, 0.0, 0.0, 1.0])
            ocov = np.zeros(9)
            ocov[0] = -1.0
        else:
            q = _matrix(np.ravel(orientation), (4,), "orientation")
            if np.linalg.norm(q) < 1e-12:
                raise InvalidValueError("orientation: expected a non-zero quaternion (x, y, z, w)")
            q = q / np.linalg.norm(q)
            ocov = _cov9(orientation_covariance, "orientation_covariance")
        wcov = _cov9(angular_velocity_covariance, "angular_velocity_covariance")
        acov = _cov9(linear_acceleration_covariance, "linear_acceleration_covariance")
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

    def write_tf_static(
        self,
        transforms: Sequence[tuple[str, str, np.ndarray]],
        stamp: float | None = None,
        topic: str = "/tf_static",
    ) -> None:
        """One latched ``tf2_msgs/TFMessage`` with ``(parent, child, T_parent_child (4, 4))`` items.

        ``stamp=None`` stamps it with the next message written (the bag's start), so a bag that
        begins with its static transforms does not start at t = 0.
        """
        if not transforms:
            raise InvalidValueError("transforms: expected at least one (parent, child, T) entry")
        checked = []
        for i, (parent, child, T) in enumerate(transforms):
            if np.asarray(T).shape != (4, 4):
                raise ShapeError(f"transforms[{i}] ({parent} -> {child}): expected shape (4, 4), got {np.asarray(T).shape}")
            checked.append((str(parent), str(child), as_transform(T, f"transforms[{i}] ({parent} -> {child})")))
        if stamp is None:
            self._deferred.append((topic, checked))
            return
        self._write_tf(topic, checked, float(stamp))

    def _flush_tf(self, stamp: float) -> None:
        deferred, self._deferred = self._deferred, []
        for topic, items in deferred:
            self._write_tf(topic, items, stamp)

    def _write_tf(self, topic: str, transforms: list[tuple[str, str, np.ndarray]], stamp: float) -> None:
        T_ = self._T
        items = []
        for parent, child, M in transforms:
            q = matrix_to_quat(M[:3, :3])
            items.append(
                T_["geometry_msgs/msg/TransformStamped"](
                    header=self._header(topic, stamp, parent),
                    child_frame_id=child,
                    transform=T_["geometry_msgs/msg/Transform"](
                        translation=T_["geometry_msgs/msg/Vector3"](x=M[0, 3], y=M[1, 3], z=M[2, 3]),
                        rotation=T_["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                    ),
                )
            )
        msg = T_["tf2_msgs/msg/TFMessage"](transforms=items)
        self.write_message(topic, "tf2_msgs/msg/TFMessage", msg, stamp, latched=True)
