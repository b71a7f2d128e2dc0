"""Iterate synchronised RGB-D ``Frame`` values out of a ROS1 or ROS2 bag, streaming.

Two passes over the bag: the first indexes the small streams (camera info, ``/tf_static``,
odometry, GPS) into arrays; the second streams colour and depth images in record-time order
through a sync window that holds only the colour images still waiting for a depth partner and
the depth images that may still be one (``stats.max_pending`` reports the most it ever held).
Each colour image is paired with the depth image of nearest stamp within ``sync_tolerance``;
colour images without one are dropped and counted. Stamps are header stamps, seconds (the
record time for images whose header stamp is zero).

Exact duplicates are dropped and counted (``stats.duplicates_dropped``): a colour or depth message
with the same topic, the same stamp and the same payload (header frame, encoding/format, size, and
the data bytes' length and CRC-32) as one already read, as in two merged copies of a bag. Two different images with one
stamp are not duplicates: both are delivered, and the localizer refuses the second ("frames must
come in increasing time order"). Odometry and GPS are indexed by stamp and interpolated, so exact
copies there change nothing and are kept.
"""

from __future__ import annotations

import logging
import math
import zlib
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import cv2
import numpy as np

from ..errors import ConfigError, CorruptBagError, InvalidValueError, ShapeError, TopicNotFoundError, TransformNotFoundError
from ._se3 import as_transform
from .encodings import decode_color, decode_depth
from .frame import Frame
from .source import BagSource, RawMessage
from .tf import TfTree
from .topics import ResolvedTopics, TopicConfig, format_topic_table, resolve_topics
from .tracks import GpsTrack, OdometryTrack, gps_track, odometry_track, stamp_of

__all__ = ["BagReader", "ReaderStats", "CameraModel", "camera_model"]

log = logging.getLogger(__name__)


@dataclass
class ReaderStats:
    """Counters of one pass over the bag (reset by each iteration)."""

    color_images: int = 0  #: colour messages read (exact duplicates not counted: ``duplicates_dropped``)
    depth_images: int = 0  #: depth messages read (likewise)
    frames: int = 0  #: frames yielded
    dropped_no_depth: int = 0  #: colour images without a depth image within the tolerance
    dropped_corrupt: int = 0  #: colour images skipped in lenient mode because a payload was bad
    no_odometry: int = 0  #: frames yielded with ``odom=None``
    no_gps: int = 0  #: frames yielded with ``gps=None``
    max_pending: int = 0  #: most images the sync window held at once
    duplicates_dropped: int = 0  #: colour + depth messages dropped as exact copies (same topic, stamp, payload)
    errors: list[str] = field(default_factory=list)  #: damage recorded in lenient mode


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of the colour image (from its CameraInfo)."""

    K: np.ndarray  #: (3, 3) float64, pixels
    D: np.ndarray  #: (N,) float64 distortion (zeros when ``K`` comes from a rectified image's P)
    width: int
    height: int
    frame_id: str
    from_projection: bool  #: K is P[:, :3] (rectified image) rather than CameraInfo.K


def camera_model(msg: Any, topic: str, use_projection: bool) -> CameraModel:
    """Parse a CameraInfo in either spelling (ROS1 ``K/D/P``, ROS2 ``k/d/p``)."""
    get = lambda a, b: np.asarray(getattr(msg, a) if hasattr(msg, a) else getattr(msg, b), np.float64)  # noqa: E731
    K, D, P = get("K", "k").reshape(3, 3), get("D", "d").ravel(), get("P", "p").reshape(3, 4)
    if use_projection and P[0, 0] > 0 and P[1, 1] > 0:
        K, D = P[:, :3].copy(), np.zeros_like(D)
    else:
        use_projection = False
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0:
        raise InvalidValueError(f"topic {topic}: camera matrix is not a calibrated K (fx, fy > 0, K[2,2] = 1): {K.tolist()}")
    return CameraModel(K, D, int(msg.width), int(msg.height), str(msg.header.frame_id), use_projection)


def _payload_digest(msg: Any) -> tuple:
    """Key of an Image / CompressedImage payload: frame, encoding or format, size, and the data's
    length and CRC-32. Only messages of the same topic and stamp are compared, so a checksum is
    enough (a cryptographic hash of every image cost about a millisecond per frame)."""
    meta = (getattr(msg.header, "frame_id", ""), getattr(msg, "encoding", None), getattr(msg, "format", None),
            getattr(msg, "height", None), getattr(msg, "width", None), getattr(msg, "step", None))
    data = getattr(msg, "data", b"")
    view = memoryview(np.ascontiguousarray(data)).cast("B") if isinstance(data, np.ndarray) else memoryview(bytes(data))
    return (*meta, view.nbytes, zlib.crc32(view))


def _same_aspect(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    return abs(a[0] / a[1] - b[0] / b[1]) <= 0.01 * (b[0] / b[1])


class BagReader:
    """Synchronised frames of a bag; iterate it (each iteration is a fresh pass).

    Args:
        path: ROS1 ``.bag`` (or a list of split ``.bag`` files) or a ROS2 bag directory.
        topics: topic names and base frame (TartanDrive 2.0 defaults, auto-detection).
        sync_tolerance: largest |t_colour - t_depth| (s) of a pair; also how far outside the
            odometry span an image may lie and still take the end pose.
        lenient: deliver the frames before any damage instead of raising ``CorruptBagError``;
            the error is then in ``stats.errors`` (and warned).
        T_base_cam: (4, 4) camera-optical -> base transform overriding ``/tf_static``.
        odom_max_gap: longest odometry interval (s) interpolated across (else ``odom=None``).
        gps_max_gap: longest interval (s) between two fixes interpolated across.
        gps_window: how far (s) the nearest fix may be when no interpolation applies.
        max_pending: bound on the colour images held waiting for depth.
        use_projection: take intrinsics from ``P`` (rectified images); None = when the image
            topic name contains ``rect``.
        resize_depth: when the depth image has the colour image's aspect ratio but another
            resolution (MultiSense depth can be coarser), resample it to the colour size with
            nearest-neighbour (no invented depths); False raises ``ShapeError`` instead.
    """

    def __init__(
        self,
        path: str | Path | Sequence[str | Path],
        topics: TopicConfig = TopicConfig(),
        sync_tolerance: float = 0.02,
        lenient: bool = False,
        T_base_cam: np.ndarray | None = None,
        *,
        odom_max_gap: float = 0.5,
        gps_max_gap: float = 1.5,
        gps_window: float = 0.25,
        max_pending: int = 64,
        use_projection: bool | None = None,
        resize_depth: bool = True,
    ) -> None:
        seconds = {"sync_tolerance": sync_tolerance, "odom_max_gap": odom_max_gap, "gps_max_gap": gps_max_gap,
                   "gps_window": gps_window}
        for name, v in seconds.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name}: expected a finite number >= 0 (seconds), got {v!r}")
        if int(max_pending) < 1:
            raise ConfigError(f"max_pending: expected >= 1, got {max_pending!r}")
        self.sync_tolerance, self.odom_max_gap = float(sync_tolerance), float(odom_max_gap)
        self.gps_max_gap, self.gps_window, self.max_pending = float(gps_max_gap), float(gps_window), int(max_pending)
        self.config = topics
        self.resize_depth = bool(resize_depth)
        self.source = BagSource(path, lenient=lenient)
        self.lenient = bool(lenient)
        self.stats = ReaderStats()
        try:
            try:
                self.topics: ResolvedTopics = resolve_topics(self.source.topics, topics, bag=self.source.name)
            except TopicNotFoundError as err:
                if self.source.damage is None:
                    raise
                raise CorruptBagError(f"{self.source.damage}; the intact part before it lacks a required topic: {err}") from None
            first = self._first(self.topics.image)
            self.camera_frame = str(first.msg.header.frame_id) if first is not None else ""
            self.camera = self._camera(use_projection)
            self.T_base_cam = self._extrinsics(T_base_cam)
        except BaseException:
            self.source.close()
            raise
        self._odometry: OdometryTrack | None = None
        self._gps: GpsTrack | None = None

    # ------------------------------------------------------------------ setup
    def _first(self, topic: str | None) -> RawMessage | None:
        if topic is None:
            return None
        gen = self.source.messages([topic])
        try:
            return next(gen, None)
        finally:
            gen.close()

    def _camera(self, use_projection: bool | None) -> CameraModel | None:
        info = self._first(self.topics.camera_info)
        if info is None:
            return None
        proj = ("rect" in self.topics.image) if use_projection is None else bool(use_projection)
        return camera_model(info.msg, info.topic, proj)

    def _extrinsics(self, override: np.ndarray | None) -> np.ndarray:
        if override is not None:
            if np.asarray(override).shape != (4, 4):
                raise ShapeError(f"T_base_cam: expected shape (4, 4), got {np.asarray(override).shape}")
            return as_transform(override, "T_base_cam")
        cam = self.camera_frame or (self.camera.frame_id if self.camera else "")
        if self.topics.tf_static is None:
            raise TransformNotFoundError(
                f"{self.source.name}: no /tf_static topic to find T_base_cam ({self.config.base_frame} <- {cam!r}); "
                f"pass T_base_cam=... or name the topic; topics in the bag:\n{format_topic_table(self.source.topics)}"
            )
        tree = TfTree.from_messages(m.msg for m in self.source.messages([self.topics.tf_static]))
        try:
            return tree.lookup(self.config.base_frame, cam)
        except TransformNotFoundError as err:
            raise TransformNotFoundError(f"{self.source.name}: {err}") from None

    @property
    def odometry(self) -> OdometryTrack | None:
        """All odometry of the bag (indexed on first use); None without an odometry topic."""
        if self._odometry is None and self.topics.odometry is not None:
            self._odometry = odometry_track(m.msg for m in self.source.messages([self.topics.odometry]))
        return self._odometry

    @property
    def gps(self) -> GpsTrack | None:
        """All GPS fixes of the bag (indexed on first use); None without a GPS topic."""
        if self._gps is None and self.topics.gps is not None:
            self._gps = gps_track(m.msg for m in self.source.messages([self.topics.gps]))
        return self._gps

    # ------------------------------------------------------------------ frames
    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def frames(self) -> Iterator[Frame]:
        """Stream the synchronised frames (see the module docstring)."""
        if self.camera is None:
            raise ConfigError(f"{self.source.name}: no camera_info topic, so no intrinsics for the frames")
        odom, gps = self.odometry, self.gps
        self.stats = st = ReaderStats()
        image, depth_topic = self.topics.image, self.topics.depth
        tol = self.sync_tolerance
        pending: deque[tuple[float, RawMessage]] = deque()
        depths: deque[tuple[float, RawMessage]] = deque(maxlen=self.max_pending)
        last_depth = last_color = -math.inf
        wanted = [image] + ([depth_topic] if depth_topic else [])
        seen: OrderedDict[tuple[str, float], set[tuple]] = OrderedDict()  # recent (topic, stamp) -> payload digests
        for m in self.source.messages(wanted):
            t = stamp_of(m.msg) or m.timestamp * 1e-9  # drivers that leave the header unstamped
            digests = seen.setdefault((m.topic, t), set())
            digest = _payload_digest(m.msg)
            if digest in digests:
                if st.duplicates_dropped == 0:
                    log.warning("%s: dropping exact duplicate image messages (first: %s at t=%.9f; merged bags?)",
                                self.source.name, m.topic, t)
                st.duplicates_dropped += 1
                continue
            digests.add(digest)
            seen.move_to_end((m.topic, t))
            while len(seen) > 4 * self.max_pending:  # copies arrive together (record-time order)
                seen.popitem(last=False)
            if m.topic == image:
                st.color_images += 1
                pending.append((t, m))
                last_color = max(last_color, t)
            else:
                st.depth_images += 1
                depths.append((t, m))
                last_depth = max(last_depth, t)
            st.max_pending = max(st.max_pending, len(pending) + len(depths))
            while pending and (depth_topic is None or last_depth > pending[0][0] + tol or len(pending) > self.max_pending):
                frame = self._emit(*pending.popleft(), depths, odom, gps)
                if frame is not None:
                    yield frame
            # depth images older than every colour image still to come (stamps ascend) are spent
            ref = pending[0][0] if pending else last_color
            while depths and depths[0][0] < ref - tol:
                depths.popleft()
        while pending:
            frame = self._emit(*pending.popleft(), depths, odom, gps)
            if frame is not None:
                yield frame
        if self.source.damage is not None:
            st.errors.append(str(self.source.damage))

    def _emit(self, t: float, m: RawMessage, depths: deque, odom: OdometryTrack | None, gps: GpsTrack | None) -> Frame | None:
        st = self.stats
        match = None
        if self.topics.depth is not None:
            best = [(abs(d - t), d, dm) for d, dm in depths if abs(d - t) <= self.sync_tolerance]
            if not best:
                st.dropped_no_depth += 1
                return None
            _, d_t, match = min(best, key=lambda b: b[0])
        rgb = self._decode(decode_color, m, t)
        if rgb is None:
            return None
        if match is None:
            depth = np.full(rgb.shape[:2], np.nan, np.float32)
        elif (depth := self._decode(decode_depth, match, d_t)) is None:
            return None
        if depth.shape != rgb.shape[:2] and self.resize_depth and _same_aspect(depth.shape, rgb.shape[:2]):
            depth = cv2.resize(depth, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
        cam = self.camera
        assert cam is not None
        size = f"{rgb.shape[1]}x{rgb.shape[0]}"
        if depth.shape != rgb.shape[:2]:
            raise ShapeError(
                f"{self.source.name}: depth {self.topics.depth} is {depth.shape[1]}x{depth.shape[0]} but image "
                f"{self.topics.image} is {size}; depth must be registered to the colour image"
            )
        if (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
            raise ShapeError(
                f"{self.source.name}: camera_info {self.topics.camera_info} is {cam.width}x{cam.height} "
                f"but image {self.topics.image} is {size}"
            )
        o = odom.interpolate(t, self.odom_max_gap, self.sync_tolerance) if odom is not None else None
        fix = gps.at(t, self.gps_max_gap, self.gps_window) if gps is not None else None
        st.no_odometry += o is None
        st.no_gps += fix is None
        frame = Frame(
            stamp=t, rgb=rgb, depth=depth, K=cam.K.copy(), D=cam.D.copy(), T_base_cam=self.T_base_cam.copy(),
            odom=None if o is None else o[0], odom_pose=None if o is None else o[1], odom_covariance=None if o is None else o[2],
            gps=fix, index=st.frames, depth_stamp=d_t if match is not None else math.nan,
        )
        st.frames += 1
        return frame

    def _decode(self, fn: Any, m: RawMessage, t: float) -> np.ndarray | None:
        """Decode one image payload; bad payloads raise, or are counted and skipped (lenient)."""
        try:
            return fn(m.msg, m.msgtype, m.topic)
        except CorruptBagError as err:
            error = CorruptBagError(f"{self.source.name}: message #{m.index} of the image pass ({m.topic}, t={t:.9f}): {err}")
            if not self.lenient:
                raise error from None
            self.stats.dropped_corrupt += 1
            self.stats.errors.append(str(error))
            log.warning("lenient read: %s", error)
            return None

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        self.source.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
