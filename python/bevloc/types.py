"""Values that cross module boundaries: registrations from matching and estimates from fusion.

World frame: the aerial map's projected CRS (e.g. UTM easting/northing), ENU, metres, float64;
yaw counter-clockwise from east, radians in (-pi, pi] (the convention of ``rust/src/lib.rs``:
-pi is reported as +pi; every yaw bevloc returns goes through ``wrap_angle``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Registration", "Estimate", "wrap_angle"]


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (rad) into (-pi, pi]: -pi (and anything that rounds onto it) maps to +pi,
    like the Rust ``geometry::wrap_angle``. NaN stays NaN."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


@dataclass(frozen=True)
class Registration:
    """One absolute position measurement of the robot in the map (a matcher's output)."""

    stamp: float  #: seconds (the image stamp the registration was computed for)
    x: float  #: world easting of the robot base, m
    y: float  #: world northing of the robot base, m
    yaw: float  #: heading of the robot base, rad, CCW from east
    covariance: np.ndarray  #: (2, 2) position covariance in the world frame, m^2
    yaw_variance: float | None  #: rad^2, None when the matcher gives no usable yaw
    score: float  #: matcher confidence (higher is better; method-specific scale)
    accepted: bool  #: False when outlier rejection refused it
    reason: str = ""  #: why it was rejected (or "ok")
    extras: dict = field(default_factory=dict)  #: method diagnostics (peak contrast, k, ...)

    @classmethod
    def rejected(cls, stamp: float, xy: np.ndarray, yaw: float, reason: str) -> Registration:
        """A refused registration at the prior ``xy`` (2,) m / ``yaw`` rad: no information
        (covariance 1e6 m^2, score -inf), with the reason."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        return cls(float(stamp), float(xy[0]), float(xy[1]), float(yaw), np.eye(2) * 1e6, None, float("-inf"), False, reason)


@dataclass(frozen=True)
class Estimate:
    """The fused pose of the robot base at one stamp."""

    stamp: float  #: seconds
    x: float  #: world easting, m
    y: float  #: world northing, m
    yaw: float  #: rad, CCW from east
    covariance: np.ndarray  #: (3, 3) marginal covariance of (x, y, yaw), world-aligned, m^2/rad^2
