"""Settings of the GTSAM fusion (odometry + registrations + GPS), with the paper's values as defaults.

Frames: the world frame is the aerial map's projected CRS (ENU, metres); body-frame quantities
(odometry increments and their noise) are in the robot base frame (FLU).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import ConfigError
from .schedule import parse_gps_mode

__all__ = ["FusionConfig", "IsamConfig", "ROBUST_KERNELS", "chi2_2dof_threshold"]

#: the robust kernels the registration factors can use (None: plain Gaussian)
ROBUST_KERNELS = ("huber", "cauchy")


def chi2_2dof_threshold(probability: float, name: str = "gate_probability") -> float:
    """Squared Mahalanobis distance below which a 2-D Gaussian sample falls with ``probability``.

    The chi-square CDF with 2 degrees of freedom is ``1 - exp(-d2 / 2)``, so the quantile is
    closed-form: ``d2 = -2 ln(1 - p)`` (p = 0.997 gives 11.62).
    """
    if not 0.0 < probability < 1.0:
        raise ConfigError(f"{name}: expected a probability in (0, 1), got {probability!r}")
    return -2.0 * math.log1p(-probability)


@dataclass(frozen=True)
class IsamConfig:
    """Parameters of ``gtsam.ISAM2`` (the online solver)."""

    relinearize_threshold: float = 0.1  #: relinearize a variable when its delta exceeds this (m, rad; gtsam default)
    relinearize_skip: int = 10  #: check for relinearization every this many updates (gtsam default)
    wildfire_threshold: float = 0.001  #: back-substitution stops where the change drops below this (m, rad)
    partial_relinearization_check: bool = True  #: check only the top of the Bayes tree for relinearization (much cheaper on long runs)
    factorization: str = "CHOLESKY"  #: "CHOLESKY" (fast) or "QR" (more robust when ill-conditioned)
    extra_updates: int = 0  #: additional empty update() calls per keyframe (more relinearization)

    def __post_init__(self) -> None:
        if not self.relinearize_threshold > 0.0:
            raise ConfigError(f"isam.relinearize_threshold: expected > 0, got {self.relinearize_threshold!r}")
        if not self.wildfire_threshold >= 0.0:
            raise ConfigError(f"isam.wildfire_threshold: expected >= 0, got {self.wildfire_threshold!r}")
        if self.relinearize_skip < 1:
            raise ConfigError(f"isam.relinearize_skip: expected >= 1, got {self.relinearize_skip!r}")
        if self.factorization not in ("CHOLESKY", "QR"):
            raise ConfigError(f"isam.factorization: expected 'CHOLESKY' or 'QR', got {self.factorization!r}")
        if self.extra_updates < 0:
            raise ConfigError(f"isam.extra_updates: expected >= 0, got {self.extra_updates!r}")


@dataclass(frozen=True)
class FusionConfig:
    """How odometry, registrations and GPS fixes are weighted and scheduled."""

    # --- odometry (used when a message carries no covariance, or odom_covariance="config") ---
    odom_covariance: str = "message"  #: "message": use the odometry's covariance when it has one; "config": always the model below
    odom_sigma_per_m: float = 0.05  #: translation sigma per metre travelled (m/m), along and across track
    odom_sigma_yaw_per_rad: float = 0.05  #: yaw sigma per radian turned (rad/rad)
    #: yaw sigma per metre travelled (rad/m): heading drift while driving straight. A random walk
    #: of 0.01 rad per sqrt(m)-step is 3.6 deg over 100 m at 0.4 m a step; a gyro or wheel bias
    #: makes the drift systematic, which a tighter model holds against the registrations' yaw
    #: (how 0.01 was chosen: docs/experiments.md)
    odom_sigma_yaw_per_m: float = 0.01
    odom_sigma_floor_m: float = 0.005  #: translation sigma added to every increment (m)
    odom_sigma_floor_rad: float = 0.001  #: yaw sigma added to every increment (rad)

    # --- registrations (the matcher's absolute position fixes) ---
    registration_rate_hz: float = 5.0  #: registrations requested per second (paper: 5 Hz)
    registration_sigma_floor_m: float = 0.5  #: sigma added to each axis of a registration covariance (m): a peaked softmax is not a 0 m error
    #: also add the registration's yaw as a factor when it has a variance (classical mode, and the
    #: learned mode with ``LearnedConfig.yaw_factor``): without it a drifting odometry heading is only
    #: corrected through the positions, and the matcher then scans at the wrong heading
    use_registration_yaw: bool = True
    registration_yaw_sigma_floor_rad: float = 0.02  #: sigma added to the registration yaw (rad)
    robust_kernel: str | None = "huber"  #: "huber", "cauchy" or None (Gaussian) on registration factors
    robust_param: float = 1.345  #: the kernel's parameter, in whitened units (sigmas)
    gate_probability: float | None = 0.997  #: Mahalanobis gate, chi-square 2-dof probability; None disables the gate
    gate_reset_after: int = 25  #: after this many consecutive gated registrations admit the next (robust kernel only); 0: never
    stamp_tolerance_s: float = 0.05  #: a registration attaches to the keyframe within this time of its stamp (s)
    #: motion confirmation (beyond the paper): a registration that passes the gate is held until
    #: a later one, made after the robot travelled between ``confirm_travel_m`` and
    #: ``confirm_max_travel_m`` (odometry), agrees with it on the displacement odometry measured
    #: (chi-square 2-dof at ``confirm_probability``, with both covariances and an odometry sigma of
    #: ``confirm_odom_drift`` per metre travelled); then both become factors, and one that no later
    #: registration confirms is dropped. It rejects registrations locked onto one map feature
    #: (they stay put while the robot drives on), which a gate centred on the estimate admits once
    #: the estimate has followed them. 0 = off; None = the localizer's mode default (learned: 5 m,
    #: classical: off); a ``FusionGraph`` alone reads None as off
    confirm_travel_m: float | None = None
    confirm_max_travel_m: float = 20.0  #: the longest travel between two registrations compared (m)
    confirm_odom_drift: float = 0.1  #: odometry position sigma per metre travelled in the comparison (m/m)
    confirm_probability: float = 0.95  #: chi-square 2-dof probability of the agreement test
    #: innovation-based covariance scaling (beyond the paper; ``gate.InnovationScale``): each
    #: source's registration covariance is multiplied by the mean squared Mahalanobis distance of
    #: its last ``innovation_window`` gated registrations to the prediction, over its expectation
    #: 2 (clipped to 1..``innovation_max_scale``), before it becomes a factor; a matcher whose
    #: registrations keep disagreeing with the fused estimate pulls it less. 0 = off; None = the
    #: localizer's mode default (combined: 20, classical and learned: off); a ``FusionGraph``
    #: alone reads None as off
    innovation_window: int | None = None
    innovation_max_scale: float = 100.0  #: the largest covariance scale (100 = 10x the std-dev)
    #: cross-check of the registrations several matchers make of one frame (combined mode; beyond
    #: the paper; ``gate.cross_check``): two whose positions disagree beyond this chi-square 2-dof
    #: probability under their summed covariances both stay out of the graph. None = off. 0.8
    #: (d^2 3.22), not a gate's 0.997: the dense matcher's covariances are wide, and at 0.997 no
    #: pair of the 17 real development drives disagreed (README "Modes on real imagery")
    cross_check_probability: float | None = 0.8

    # --- GPS ---
    gps_mode: str = "every:10"  #: "every:SECONDS", "all", "first" or "none" (paper: a fix every 10 s, semi-open loop)
    gps_outages: tuple[tuple[float, float], ...] = ()  #: (start, end) seconds since the first frame with no GPS
    gps_sigma_m: float = 2.0  #: GPS position sigma when a fix has no usable covariance (m)
    gps_use_message_covariance: bool = True  #: use the NavSatFix ENU covariance when it is given

    # --- initial pose P0 ---
    initial_position: tuple[float, float] | None = None  #: world (x, y) of P0 (m); None: the first GPS fix
    initial_yaw: float | None = None  #: heading of P0 (rad, CCW from east); None: from odometry or the GPS track
    yaw_from_odometry: bool = True  #: the odometry frame is ENU-aligned (INS with compass): its yaw is the world yaw
    initial_yaw_sigma_rad: float = 0.05  #: prior sigma on the P0 heading from initial_yaw / odometry (rad)
    initial_position_sigma_m: float = 2.0  #: prior sigma on an initial_position given by the user (m)
    heading_min_travel_m: float = 5.0  #: GPS track length before the heading is estimated from it (m)

    isam: IsamConfig = field(default_factory=IsamConfig)  #: the online solver's parameters
    #: the online solver keeps the keyframes of the last this many seconds (a fixed-lag iSAM2,
    #: ``fusion/online.py``); older ones are marginalised out, so its cost per frame and its memory
    #: stay flat on long drives. 30 s (300 keyframes at 10 Hz) is far more than what registrations
    #: (the newest keyframe), the gate (its marginal) and the motion confirmation (up to 20 m back)
    #: read, so the estimates barely change (tests/fusion/test_online.py); None keeps every keyframe
    #: (the unbounded iSAM2, whose cost per frame grows with the drive). ``smooth()`` always solves
    #: the whole drive
    online_lag_s: float | None = 30.0

    def __post_init__(self) -> None:
        positive = (
            "odom_sigma_floor_m", "odom_sigma_floor_rad", "registration_rate_hz", "gps_sigma_m",
            "initial_yaw_sigma_rad", "initial_position_sigma_m", "heading_min_travel_m", "robust_param",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ConfigError(f"{name}: expected a finite value > 0, got {v!r}")
        non_negative = (
            "odom_sigma_per_m", "odom_sigma_yaw_per_rad", "odom_sigma_yaw_per_m", "registration_sigma_floor_m",
            "registration_yaw_sigma_floor_rad", "stamp_tolerance_s",
        )
        for name in non_negative:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"{name}: expected a finite value >= 0, got {v!r}")
        if self.odom_covariance not in ("message", "config"):
            raise ConfigError(f"odom_covariance: expected 'message' or 'config', got {self.odom_covariance!r}")
        if self.robust_kernel is not None and self.robust_kernel not in ROBUST_KERNELS:
            raise ConfigError(f"robust_kernel: expected one of {ROBUST_KERNELS} or None, got {self.robust_kernel!r}")
        if self.gate_probability is not None:
            chi2_2dof_threshold(self.gate_probability)
        if self.cross_check_probability is not None:
            chi2_2dof_threshold(self.cross_check_probability, "cross_check_probability")
        if self.confirm_travel_m is not None and not (math.isfinite(self.confirm_travel_m) and 0.0 <= self.confirm_travel_m < self.confirm_max_travel_m):
            raise ConfigError(f"confirm_travel_m: expected None or 0 <= confirm_travel_m < confirm_max_travel_m "
                              f"({self.confirm_max_travel_m!r}), got {self.confirm_travel_m!r}")
        if not (math.isfinite(self.confirm_odom_drift) and self.confirm_odom_drift >= 0.0):
            raise ConfigError(f"confirm_odom_drift: expected a finite value >= 0, got {self.confirm_odom_drift!r}")
        chi2_2dof_threshold(self.confirm_probability, "confirm_probability")
        if (self.innovation_window is not None and self.innovation_window < 0) or not (math.isfinite(self.innovation_max_scale) and self.innovation_max_scale >= 1.0):
            raise ConfigError(f"innovation_window >= 0 and innovation_max_scale >= 1 expected, got {self.innovation_window!r}, "
                              f"{self.innovation_max_scale!r}")
        if self.gate_reset_after < 0:
            raise ConfigError(f"gate_reset_after: expected >= 0, got {self.gate_reset_after!r}")
        if self.online_lag_s is not None and not (
            isinstance(self.online_lag_s, (int, float)) and not isinstance(self.online_lag_s, bool)
            and math.isfinite(self.online_lag_s) and self.online_lag_s > 0.0
        ):
            raise ConfigError(f"online_lag_s: expected None or a finite time > 0 s, got {self.online_lag_s!r}")
        parse_gps_mode(self.gps_mode)  # raises ConfigError naming gps_mode
        for interval in self.gps_outages:
            if len(interval) != 2 or not interval[0] < interval[1]:
                raise ConfigError(f"gps_outages: expected (start, end) pairs with start < end, got {interval!r}")
        if self.initial_position is not None and (
            len(self.initial_position) != 2 or not all(math.isfinite(v) for v in self.initial_position)
        ):
            raise ConfigError(f"initial_position: expected a finite (x, y), got {self.initial_position!r}")
        if self.initial_yaw is not None and not math.isfinite(self.initial_yaw):
            raise ConfigError(f"initial_yaw: expected a finite angle in rad, got {self.initial_yaw!r}")
        if parse_gps_mode(self.gps_mode).kind == "none":
            if self.initial_position is None:
                raise ConfigError("initial_position: required when gps_mode is 'none' (no GPS fix gives P0)")
            if self.initial_yaw is None and not self.yaw_from_odometry:
                raise ConfigError(
                    "initial_yaw: required when gps_mode is 'none' and yaw_from_odometry is False "
                    "(no GPS track gives the heading)"
                )

    @property
    def gate_threshold(self) -> float | None:
        """The squared Mahalanobis distance a registration must stay below, or None (no gate)."""
        return None if self.gate_probability is None else chi2_2dof_threshold(self.gate_probability)

    @property
    def cross_check_threshold(self) -> float | None:
        """The largest squared Mahalanobis distance between two registrations of one frame that
        agree (``cross_check_probability``), or None (no cross-check)."""
        p = self.cross_check_probability
        return None if p is None else chi2_2dof_threshold(p, "cross_check_probability")

    @property
    def confirm_threshold(self) -> float:
        """The chi-square 2-dof bound of the motion confirmation's agreement test."""
        return chi2_2dof_threshold(self.confirm_probability, "confirm_probability")
