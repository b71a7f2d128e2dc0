"""The initial pose P0: position from the first GPS fix, heading from the best source available.

Heading sources, in order: the user's ``initial_yaw``; the odometry's yaw when the odometry frame
is ENU-aligned (an INS with a compass, ``yaw_from_odometry``); otherwise the GPS track, once the
robot has moved ``heading_min_travel_m``: the rotation that best aligns the odometry path (in
P0's body frame) with the GPS path, which stays right when the robot turns or reverses.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..types import wrap_angle
from .config import FusionConfig
from .factors import as_covariance

__all__ = ["GpsLike", "WorldFix", "InitialPose", "gps_to_world", "heading_from_track", "InitialPoseFinder"]

#: (latitude deg, longitude deg) -> world (x, y) m, e.g. ``AerialMap.latlon_to_world``
ToWorld = Callable[[float, float], "tuple[float, float] | np.ndarray"]


class GpsLike(Protocol):
    """What fusion reads from a GPS fix (``bevloc.io`` ``GpsFix`` satisfies it)."""

    latitude: float  #: degrees
    longitude: float  #: degrees
    position_covariance: np.ndarray | None  #: (3, 3) ENU m^2, all zero / None when unknown


@dataclass(frozen=True)
class WorldFix:
    """A GPS fix projected into the world frame."""

    stamp: float  #: s
    xy: np.ndarray  #: (2,) world position, m
    covariance: np.ndarray  #: (2, 2) world-frame covariance, m^2


@dataclass(frozen=True)
class InitialPose:
    """P0 and the prior put on it."""

    stamp: float  #: s, the stamp of the keyframe P0 belongs to
    x: float  #: world m
    y: float  #: world m
    yaw: float  #: rad
    position_covariance: np.ndarray  #: (2, 2) world m^2
    yaw_sigma: float  #: rad
    heading_source: str  #: "initial_yaw", "odometry" or "gps_track"


def gps_to_world(stamp: float, fix: GpsLike, to_world: ToWorld, config: FusionConfig) -> WorldFix | None:
    """Project a fix with ``to_world``; None for a fix without a position (status < 0, NaN, unprojectable).

    The NavSatFix covariance is ENU; the map's projected CRS is ENU up to the grid convergence
    (a degree or two in UTM), which is ignored here.
    """
    if getattr(fix, "status", 0) is not None and getattr(fix, "status", 0) < 0:
        return None
    lat, lon = float(fix.latitude), float(fix.longitude)
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return None
    xy = np.asarray(to_world(lat, lon), dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(xy)):
        return None  # outside the projection's domain (pyproj gives inf)
    cov = None
    raw = getattr(fix, "position_covariance", None)
    if config.gps_use_message_covariance and raw is not None:
        c3 = np.asarray(raw, dtype=np.float64)
        if c3.shape == (3, 3) and np.all(np.isfinite(c3)) and np.any(c3 != 0.0):
            cov = as_covariance(c3[:2, :2], "gps.position_covariance", 2)
            if np.linalg.eigvalsh(cov)[0] <= 0.0:
                cov = None
    if cov is None:
        cov = np.eye(2) * config.gps_sigma_m**2
    return WorldFix(float(stamp), xy, cov)


def heading_from_track(odom_body0: np.ndarray, gps_delta: np.ndarray, gps_sigma: float) -> tuple[float, float]:
    """Heading of P0 (rad) aligning the odometry path with the GPS path, and its sigma (rad).

    ``odom_body0`` (N, 2): odometry positions relative to P0, in P0's body frame (m);
    ``gps_delta`` (N, 2): GPS positions relative to P0's fix, world frame (m). Solves
    ``min_theta sum |gps_i - R(theta) odom_i|^2`` in closed form; the sigma is the first-order
    spread of that angle for GPS noise ``gps_sigma`` (m per axis) on every fix and on the anchor.
    """
    d = np.asarray(odom_body0, dtype=np.float64)
    g = np.asarray(gps_delta, dtype=np.float64)
    cross = float(np.sum(d[:, 0] * g[:, 1] - d[:, 1] * g[:, 0]))
    dot = float(np.sum(d[:, 0] * g[:, 0] + d[:, 1] * g[:, 1]))
    yaw = math.atan2(cross, dot)
    lever2 = float(np.sum(d * d))
    lever_max2 = float(np.max(np.sum(d * d, axis=1)))
    sigma = gps_sigma * math.sqrt(1.0 / max(lever2, 1e-12) + 1.0 / max(lever_max2, 1e-12))
    return float(wrap_angle(yaw)), sigma


class InitialPoseFinder:
    """Collects the first frames until P0 is known.

    Feed every frame (from the first one with a position) to :meth:`offer`; it returns the
    :class:`InitialPose` as soon as the heading is known, else None.
    """

    def __init__(self, config: FusionConfig) -> None:
        self.config = config
        self._anchor_stamp: float | None = None
        self._anchor_xy: np.ndarray | None = None
        self._anchor_cov: np.ndarray | None = None
        self._anchor_odom: np.ndarray | None = None
        self._track_ref: tuple[np.ndarray, np.ndarray] | None = None  # odometry and world xy of the first fix
        self._odom_body: list[np.ndarray] = []
        self._gps_delta: list[np.ndarray] = []

    @property
    def anchored(self) -> bool:
        """True once P0's position (and keyframe) is fixed."""
        return self._anchor_stamp is not None

    def offer(self, stamp: float, odom: np.ndarray, fix: WorldFix | None) -> InitialPose | None:
        """Offer one frame: its odometry ``[x, y, yaw]`` (odom frame) and its projected fix or None."""
        cfg = self.config
        if self._anchor_stamp is None:
            if cfg.initial_position is not None:
                xy = np.asarray(cfg.initial_position, dtype=np.float64)
                cov = np.eye(2) * cfg.initial_position_sigma_m**2
            elif fix is not None:
                xy, cov = fix.xy, fix.covariance
            else:
                return None
            self._anchor_stamp, self._anchor_xy, self._anchor_cov = float(stamp), xy, cov
            self._anchor_odom = np.asarray(odom, dtype=np.float64)
            if cfg.initial_yaw is not None:
                return self._pose(float(wrap_angle(cfg.initial_yaw)), cfg.initial_yaw_sigma_rad, "initial_yaw")
            if cfg.yaw_from_odometry:
                return self._pose(float(wrap_angle(odom[2])), cfg.initial_yaw_sigma_rad, "odometry")
            return None if fix is None else self._track(odom, fix)
        if fix is None:
            return None
        return self._track(odom, fix)

    def _track(self, odom: np.ndarray, fix: WorldFix) -> InitialPose | None:
        """Accumulate the GPS track; P0 once it is ``heading_min_travel_m`` long.

        The track starts at the first fix (which may come after P0's keyframe when P0's position
        was given by the user); the fitted heading is that of the track's first frame, carried
        to P0's keyframe with the odometry's relative yaw.
        """
        cfg = self.config
        if self._track_ref is None:
            self._track_ref = (np.asarray(odom, dtype=np.float64), fix.xy)
            return None
        ref_odom, ref_xy = self._track_ref
        c, s = math.cos(ref_odom[2]), math.sin(ref_odom[2])
        dx, dy = odom[0] - ref_odom[0], odom[1] - ref_odom[1]
        self._odom_body.append(np.array([c * dx + s * dy, -s * dx + c * dy]))
        self._gps_delta.append(fix.xy - ref_xy)
        if np.hypot(*self._gps_delta[-1]) < cfg.heading_min_travel_m:
            return None
        if np.hypot(*self._odom_body[-1]) < 0.5 * cfg.heading_min_travel_m:
            return None  # GPS moved but odometry did not (a jump): wait for a consistent track
        gps_sigma = math.sqrt(max(float(np.trace(fix.covariance)) / 2.0, 1e-12))
        yaw_ref, sigma = heading_from_track(np.array(self._odom_body), np.array(self._gps_delta), gps_sigma)
        yaw = float(wrap_angle(yaw_ref + self._anchor_odom[2] - ref_odom[2]))
        return self._pose(yaw, max(sigma, cfg.initial_yaw_sigma_rad), "gps_track")

    def _pose(self, yaw: float, sigma: float, source: str) -> InitialPose:
        return InitialPose(
            stamp=self._anchor_stamp,
            x=float(self._anchor_xy[0]),
            y=float(self._anchor_xy[1]),
            yaw=yaw,
            position_covariance=self._anchor_cov,
            yaw_sigma=float(sigma),
            heading_source=source,
        )
