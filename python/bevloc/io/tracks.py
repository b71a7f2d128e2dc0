"""Odometry and GPS as time-indexed arrays, interpolated at image stamps.

Odometry: SE(2) interpolation of ``T_odom_base`` (translation linear, yaw along the shortest
arc); the full SE(3) pose interpolates translation linearly and rotation by quaternion slerp.
GPS: latitude/longitude/altitude linear between two valid fixes at most ``max_gap`` apart, else
the nearest fix within ``window``, else None. Outside the recorded span nothing is extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from ..errors import EmptyInputError
from ..types import wrap_angle
from ._se3 import make_transform, quat_to_matrix, yaw_of
from .frame import GpsFix

__all__ = ["OdometryTrack", "GpsTrack", "ImuTrack", "odometry_track", "gps_track", "imu_track", "stamp_of", "slerp"]


def stamp_of(msg: Any) -> float:
    """Header stamp of a message, seconds."""
    st = msg.header.stamp
    return st.sec + st.nanosec * 1e-9


def slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions ``(x, y, z, w)`` (shortest path)."""
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    th = 2.0 * float(np.arctan2(np.linalg.norm(q1 - q0), np.linalg.norm(q1 + q0)))  # stable near 0
    if th < 1e-9:  # (nearly) equal rotations: the normalised chord is exact to rounding
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    q = (np.sin((1 - a) * th) * q0 + np.sin(a * th) * q1) / np.sin(th)
    return q / np.linalg.norm(q)


@dataclass(frozen=True)
class OdometryTrack:
    """Every odometry message of a topic, sorted by stamp."""

    stamps: np.ndarray  #: (N,) float64 seconds
    xyyaw: np.ndarray  #: (N, 3) float64 SE(2) [x, y, yaw] of T_odom_base
    poses: np.ndarray  #: (N, 4, 4) float64 full T_odom_base
    quats: np.ndarray  #: (N, 4) float64 orientation (x, y, z, w)
    covariance: np.ndarray  #: (N, 3, 3) float64 covariance of (x, y, yaw)
    frame_id: str = ""  #: odometry frame (header.frame_id)
    child_frame_id: str = ""  #: body frame (child_frame_id)

    def __len__(self) -> int:
        return int(self.stamps.size)

    def _at(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xy = self.xyyaw[i].copy()
        xy[2] = wrap_angle(xy[2])  # a track built by hand may hold -pi; bevloc reports (-pi, pi]
        return xy, self.poses[i].copy(), self.covariance[i].copy()

    def interpolate(self, t: float, max_gap: float, tolerance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(xyyaw (3,), T (4, 4), cov (3, 3))`` at ``t``, or None outside the span / across a gap.

        ``tolerance``: how far (s) before the first / after the last message ``t`` may lie and still
        take that message's pose; ``max_gap``: longest interval (s) interpolated across.
        """
        s = self.stamps
        if s.size == 0:
            return None
        i = int(np.searchsorted(s, t))
        if i < s.size and s[i] == t:
            return self._at(i)
        if i == 0 or i == s.size:
            j = 0 if i == 0 else s.size - 1
            if abs(s[j] - t) <= tolerance:
                return self._at(j)
            return None
        t0, t1 = s[i - 1], s[i]
        if t1 - t0 > max_gap:
            return None
        a = (t - t0) / (t1 - t0)
        p0, p1 = self.xyyaw[i - 1], self.xyyaw[i]
        xy = p0[:2] + a * (p1[:2] - p0[:2])
        yaw = float(wrap_angle(p0[2] + a * float(wrap_angle(p1[2] - p0[2]))))
        q = slerp(self.quats[i - 1], self.quats[i], a)
        trans = self.poses[i - 1][:3, 3] + a * (self.poses[i][:3, 3] - self.poses[i - 1][:3, 3])
        cov = (1 - a) * self.covariance[i - 1] + a * self.covariance[i]
        return np.array([xy[0], xy[1], yaw]), make_transform(quat_to_matrix(q), trans), cov


def odometry_track(msgs: Iterable[Any]) -> OdometryTrack:
    """Build an ``OdometryTrack`` from ``nav_msgs/Odometry`` messages (any order)."""
    rows = []
    frame = child = ""
    for m in msgs:
        p, o = m.pose.pose.position, m.pose.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
        R = quat_to_matrix(q)
        cov6 = np.asarray(m.pose.covariance, dtype=np.float64).reshape(6, 6)
        idx = [0, 1, 5]
        rows.append((stamp_of(m), make_transform(R, [p.x, p.y, p.z]), q / np.linalg.norm(q), cov6[np.ix_(idx, idx)]))
        frame, child = m.header.frame_id, m.child_frame_id
    if not rows:
        z = np.zeros((0,))
        return OdometryTrack(z, np.zeros((0, 3)), np.zeros((0, 4, 4)), np.zeros((0, 4)), np.zeros((0, 3, 3)))
    rows.sort(key=lambda r: r[0])
    stamps = np.array([r[0] for r in rows])
    poses = np.stack([r[1] for r in rows])
    xyyaw = np.stack([[T[0, 3], T[1, 3], yaw_of(T[:3, :3])] for T in poses])
    return OdometryTrack(stamps, xyyaw, poses, np.stack([r[2] for r in rows]), np.stack([r[3] for r in rows]), frame, child)


@dataclass(frozen=True)
class GpsTrack:
    """Every NavSatFix of a topic, sorted by stamp (fixes with status < 0 included)."""

    stamps: np.ndarray  #: (N,) float64 seconds
    latitude: np.ndarray  #: (N,) degrees
    longitude: np.ndarray  #: (N,) degrees
    altitude: np.ndarray  #: (N,) metres
    covariance: np.ndarray  #: (N, 3, 3) ENU m^2
    status: np.ndarray  #: (N,) int8 NavSatStatus

    def __len__(self) -> int:
        return int(self.stamps.size)

    def at(self, t: float, max_gap: float, window: float) -> GpsFix | None:
        """The fix at ``t`` from valid fixes (status >= 0): interpolated, nearest, or None."""
        ok = self.status >= 0
        s = self.stamps[ok]
        if s.size == 0:
            return None
        lat, lon, alt, cov, st = (a[ok] for a in (self.latitude, self.longitude, self.altitude, self.covariance, self.status))
        i = int(np.searchsorted(s, t))
        if 0 < i < s.size and s[i] - s[i - 1] <= max_gap and s[i] != t:
            a = (t - s[i - 1]) / (s[i] - s[i - 1])
            mix = lambda v: (1 - a) * v[i - 1] + a * v[i]  # noqa: E731
            return GpsFix(float(t), float(mix(lat)), float(mix(lon)), float(mix(alt)), mix(cov), int(min(st[i - 1], st[i])))
        cands = [j for j in (i - 1, i) if 0 <= j < s.size]
        j = min(cands, key=lambda k: abs(s[k] - t))
        if abs(s[j] - t) > window:
            return None
        return GpsFix(float(s[j]), float(lat[j]), float(lon[j]), float(alt[j]), cov[j].copy(), int(st[j]))


def gps_track(msgs: Iterable[Any]) -> GpsTrack:
    """Build a ``GpsTrack`` from ``sensor_msgs/NavSatFix`` messages (any order)."""
    rows = sorted(
        (
            (stamp_of(m), m.latitude, m.longitude, m.altitude,
             np.asarray(m.position_covariance, np.float64).reshape(3, 3), m.status.status)
            for m in msgs
        ),
        key=lambda r: r[0],
    )
    if not rows:
        z = np.zeros((0,))
        return GpsTrack(z, z, z, z, np.zeros((0, 3, 3)), np.zeros((0,), np.int8))
    cols = list(zip(*rows))
    return GpsTrack(
        np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3]), np.stack(cols[4]), np.array(cols[5], np.int8)
    )


@dataclass(frozen=True)
class ImuTrack:
    """Every ``sensor_msgs/Imu`` of a topic, sorted by stamp (in the IMU's frame)."""

    stamps: np.ndarray  #: (N,) float64 seconds
    angular_velocity: np.ndarray  #: (N, 3) rad/s
    linear_acceleration: np.ndarray  #: (N, 3) m/s^2
    orientation: np.ndarray  #: (N, 4) quaternion (x, y, z, w); NaN rows where the IMU gives none
    frame_id: str = ""  #: header.frame_id of the last message

    def __len__(self) -> int:
        return int(self.stamps.size)


def imu_track(msgs: Iterable[Any]) -> ImuTrack:
    """Build an ``ImuTrack`` from ``sensor_msgs/Imu`` messages (any order)."""
    rows = []
    frame = ""
    for m in msgs:
        w, a, o = m.angular_velocity, m.linear_acceleration, m.orientation
        q = [o.x, o.y, o.z, o.w] if m.orientation_covariance[0] != -1 else [np.nan] * 4
        rows.append((stamp_of(m), [w.x, w.y, w.z], [a.x, a.y, a.z], q))
        frame = m.header.frame_id
    rows.sort(key=lambda r: r[0])
    if not rows:
        return ImuTrack(np.zeros((0,)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)))
    cols = list(zip(*rows))
    w, a, q = (np.array(c, np.float64) for c in cols[1:])
    return ImuTrack(np.array(cols[0]), w, a, q, frame)


def require(track: OdometryTrack | GpsTrack | ImuTrack, what: str) -> None:
    if len(track) == 0:
        raise EmptyInputError(f"{what}: the topic has no messages")
