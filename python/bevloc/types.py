"""Values that cross module boundaries: registrations from matching (with what the matcher did,
for timings and pictures) and estimates from fusion.

World frame: the aerial map's projected CRS (e.g. UTM easting/northing), ENU, metres, float64;
yaw counter-clockwise from east, radians in (-pi, pi] (the convention of ``rust/src/lib.rs``:
-pi is reported as +pi; every yaw bevloc returns goes through ``wrap_angle``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = ["Registration", "RegistrationDiagnostics", "ScanVolume", "Estimate", "wrap_angle"]


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (rad) into (-pi, pi]: -pi (and anything that rounds onto it) maps to +pi,
    like the Rust ``geometry::wrap_angle``. NaN stays NaN."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


@dataclass(frozen=True, eq=False)  # holds arrays
class ScanVolume:
    """The correlation volume one registration scanned, and what pictures of it need.

    ``frame="map"`` (classical): axis U runs east and V north of the map-aligned target, one plane
    per scanned yaw, and ``bev`` is the coloured BEV that was matched. ``frame="body"`` (learned):
    the fine scores of the best window, U forward and V left at ``yaws[0]`` (its position volume),
    on a lattice of ``step_m`` around ``center``; ``chip_geometry`` (a ``bevloc.maps.ChipGeometry``)
    cuts the aerial chip at that pose.
    """

    volume: np.ndarray  #: (R, U, V) scores per scanned yaw and offset (-inf = not scanned)
    frame: Literal["map", "body"]  #: the layout of U and V (above)
    center: np.ndarray  #: (2,) world m: the scan's centre (classical: the prior; learned: the window's)
    yaws: np.ndarray  #: (R,) absolute yaws of the planes, rad
    step_m: float  #: lattice step of U and V, m
    bev: tuple[np.ndarray, np.ndarray] | None = None  #: classical: (colour (3, nx, ny), weight (nx, ny)) matched
    chip_geometry: Any = None  #: learned: the fine chips' ``ChipGeometry``


@dataclass(frozen=True)
class RegistrationDiagnostics:
    """What a matcher did for one registration, for the run summary, pictures and recordings
    (nothing here feeds the estimate)."""

    #: wall seconds of the matcher's stages inside ``register``, by the stage names the run
    #: summary reports (``timings_ms``): "register" and, classical, "bev_render" (the window
    #: stacked into one BEV) or, learned, "ground_window" (the embedding)
    seconds: dict[str, float] = field(default_factory=dict)
    scan: ScanVolume | None = None  #: the scanned volume (None when refused before any scan)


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
    #: timings and the scanned volume (not compared: pictures only)
    diagnostics: RegistrationDiagnostics = field(default_factory=RegistrationDiagnostics, compare=False, repr=False)

    @classmethod
    def rejected(cls, stamp: float, xy: np.ndarray, yaw: float, reason: str,
                 diagnostics: RegistrationDiagnostics | None = None) -> Registration:
        """A refused registration at the prior ``xy`` (2,) m / ``yaw`` rad: no information
        (covariance 1e6 m^2, score -inf), with the reason."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        return cls(float(stamp), float(xy[0]), float(xy[1]), float(yaw), np.eye(2) * 1e6, None, float("-inf"), False, reason,
                   diagnostics=diagnostics or RegistrationDiagnostics())


@dataclass(frozen=True)
class Estimate:
    """The fused pose of the robot base at one stamp."""

    stamp: float  #: seconds
    x: float  #: world easting, m
    y: float  #: world northing, m
    yaw: float  #: rad, CCW from east
    covariance: np.ndarray  #: (3, 3) marginal covariance of (x, y, yaw), world-aligned, m^2/rad^2
