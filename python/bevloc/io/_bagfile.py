"""The bag file behind ``BagWriter`` (``bevloc.io.writer``): its options, the atomic lifecycle
(a temporary bag beside the target, renamed into place on a clean close), the typestore, the
connections and headers, ``write_message`` for any message, and the latched ``/tf_static``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self, Sequence

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..errors import BagError, ConfigError, InvalidValueError, ShapeError
from ._se3 import as_transform, matrix_to_quat

__all__ = ["BagFile", "stamp_to_time", "check_matrix", "cov9"]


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


def check_matrix(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    m = np.asarray(a, dtype=np.float64)
    if m.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InvalidValueError(f"{name}: contains NaN/inf")
    return m


def cov9(a: Any, name: str) -> np.ndarray:
    """A (3, 3) covariance as the 9 row-major values of a message (zeros when None)."""
    return np.zeros(9) if a is None else check_matrix(a, (3, 3), name).ravel()


class BagFile:
    """One bag being written: ``BagWriter`` without the sensor messages (its docstring has the
    arguments)."""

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
    def open(self) -> Self:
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

    def __enter__(self) -> Self:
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

    # ---------------------------------------------------------------- static transforms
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
