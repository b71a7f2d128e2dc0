"""Whole-bag helpers: a topic summary, and odometry / GPS tracks as arrays (for evaluation)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from .source import BagSource
from .topics import TopicConfig, resolve_topics
from .tracks import GpsTrack, ImuTrack, OdometryTrack, gps_track, imu_track, odometry_track, require

__all__ = ["BagSummary", "bag_summary", "read_odometry", "read_gps", "read_imu"]

PathLike = str | Path | Sequence[str | Path]


@dataclass(frozen=True)
class BagSummary:
    """What a bag holds."""

    path: str  #: the bag (several split files joined by ", ")
    kind: str  #: ``ros1``, ``mcap`` or ``sqlite3``
    topics: dict[str, tuple[str, int]]  #: topic -> (message type, message count)
    start: float  #: first record time, s (0 when empty)
    end: float  #: last record time, s
    message_count: int
    damage: str | None  #: the damage found (lenient summaries of damaged bags), else None

    @property
    def duration(self) -> float:
        """Seconds between the first and last record."""
        return max(0.0, self.end - self.start)


def bag_summary(path: PathLike, lenient: bool = False) -> BagSummary:
    """Topics, types, counts and time span; ``lenient`` summarises the intact part of a damaged bag."""
    with BagSource(path, lenient=lenient) as src:
        topics = {t: (ty, src.counts.get(t, 0)) for t, ty in src.topics.items()}
        end = src.end_ns - 1 if src.end_ns and not src.recovering else src.end_ns
        return BagSummary(
            src.name, src.kind, topics, src.start_ns / 1e9, max(end, src.start_ns) / 1e9,
            sum(c for _, c in topics.values()), None if src.damage is None else str(src.damage),
        )


def _topic(src: BagSource, role: str, topic: str | None) -> str:
    cfg = TopicConfig(required=(role,), **({role: topic} if topic else {}))
    resolved = resolve_topics(src.topics, cfg, bag=src.name, roles=(role,))
    name = getattr(resolved, role)
    assert name is not None
    return name


def _read_track(path: PathLike, role: str, topic: str | None, lenient: bool, build):
    """All messages of the ``role`` topic of a bag, turned into a track by ``build``."""
    with BagSource(path, lenient=lenient) as src:
        name = _topic(src, role, topic)
        track = build(m.msg for m in src.messages([name]))
    require(track, f"{src.name} {name}")
    return track


def read_odometry(path: PathLike, topic: str | None = None, lenient: bool = False) -> OdometryTrack:
    """Every ``nav_msgs/Odometry`` of ``topic`` (default: TartanDrive's, else the only one)."""
    return _read_track(path, "odometry", topic, lenient, odometry_track)


def read_gps(path: PathLike, topic: str | None = None, lenient: bool = False) -> GpsTrack:
    """Every ``sensor_msgs/NavSatFix`` of ``topic`` (default: TartanDrive's, else the only one)."""
    return _read_track(path, "gps", topic, lenient, gps_track)


def read_imu(path: PathLike, topic: str | None = None, lenient: bool = False) -> ImuTrack:
    """Every ``sensor_msgs/Imu`` of ``topic`` (default: TartanDrive's, else the only one)."""
    return _read_track(path, "imu", topic, lenient, imu_track)
