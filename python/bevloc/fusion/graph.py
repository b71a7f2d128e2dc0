"""The Pose2 factor graph fusing odometry, registrations and GPS (the paper's pose estimation).

World frame: the map's projected CRS (ENU, metres); one ``gtsam.Pose2`` per keyframe (every frame
given to :meth:`FusionGraph.add_frame`), keys ``0, 1, 2, ...`` from P0. Factors:

* P0: a world-frame position prior (the first GPS fix) and a heading prior;
* ``BetweenFactorPose2`` from consecutive odometry poses (body-frame increment and noise);
* registrations: world-frame position factors (robust kernel), optionally a yaw factor, admitted
  through a Mahalanobis gate against the current iSAM2 marginal and, optionally, held until a
  later registration confirms them (``FusionConfig.confirm_travel_m``; both in ``gate``);
* GPS fixes: world-frame position factors on the configured schedule.

Online, iSAM2 is updated per keyframe over the last ``FusionConfig.online_lag_s`` seconds (older
keyframes are marginalised out and keep their last estimate: ``online``); :meth:`FusionGraph.smooth`
runs a final Levenberg-Marquardt pass over every factor for the batch result.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace

import gtsam
import numpy as np

from ..errors import ConfigError, InvalidValueError, ShapeError
from ..types import Estimate, Registration, wrap_angle
from .config import FusionConfig
from .factors import (
    as_covariance,
    body_to_world_covariance,
    configured_odometry_covariance,
    message_increment_covariance,
    position_factor,
    yaw_factor,
)
from .gate import HeldRegistration, InnovationScale, MahalanobisGate, MotionConfirmation, RegistrationRecord, cross_check
from .initial import GpsLike, InitialPose, InitialPoseFinder, ToWorld, WorldFix, gps_to_world
from .online import OnlineSmoother
from .schedule import GpsSchedule, RateLimiter

__all__ = ["FusionGraph", "RegistrationRecord"]


@dataclass
class _Frame:
    stamp: float
    odom: np.ndarray
    odom_cov: np.ndarray | None
    inc_cov: np.ndarray | None
    fix: WorldFix | None


def _pose(v: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(v[0]), float(v[1]), float(v[2]))


class FusionGraph:
    """Online (iSAM2) and batch (LM) fusion of odometry, registrations and GPS.

    ``to_world`` projects (latitude, longitude) in degrees to world (x, y) metres, e.g.
    ``AerialMap.latlon_to_world``; it is only needed when GPS fixes are given as lat/lon.
    """

    def __init__(self, config: FusionConfig | None = None, to_world: ToWorld | None = None) -> None:
        self.config = config or FusionConfig()
        self.to_world = to_world
        self._all_factors = gtsam.NonlinearFactorGraph()  # every factor, for smooth()
        self._new_factors = gtsam.NonlinearFactorGraph()  # not yet given to iSAM2
        self._new_values = gtsam.Values()
        self._schedule = GpsSchedule(self.config.gps_mode, self.config.gps_outages)
        self._rate = RateLimiter(self.config.registration_rate_hz)
        self._finder = InitialPoseFinder(self.config)
        self._buffer: list[_Frame] = []  # frames waiting for P0
        self._stamps: list[float] = []  # stamp of keyframe k
        self._isam = OnlineSmoother(self.config, self._stamps)  # iSAM2, over a fixed lag or unbounded
        self._last: _Frame | None = None  # the latest keyframe's inputs
        self._latest_pose: gtsam.Pose2 | None = None  # current estimate of the latest keyframe
        self._gate = MahalanobisGate(self.config.gate_threshold, self.config.gate_reset_after)
        self._odom: list[np.ndarray] = []  # odometry pose [x, y, yaw] of keyframe k
        self._travel: list[float] = []  # odometry path length from keyframe 0 to k (m)
        self._confirms: dict[str, MotionConfirmation] = {}  # per registration source
        self._scales: dict[str, InnovationScale] = {}  # per registration source
        self._pending_odometry: tuple[gtsam.Pose2, np.ndarray] | None = None  # newest increment, its covariance
        self._prev_stamp: float | None = None
        self.initial_pose: InitialPose | None = None  #: P0 once known
        self.registrations: list[RegistrationRecord] = []  #: every registration offered, in order
        self.n_dropped_frames = 0  #: frames before P0's keyframe (no position known yet)
        self.n_gps_factors = 0  #: GPS fixes that became factors (P0's fix not counted)
        self.n_gps_invalid = 0  #: GPS fixes without a usable position (no fix, NaN, outside the projection)

    # ----------------------------------------------------------------------------- inputs
    @property
    def initialized(self) -> bool:
        """True once P0 is known and keyframes are being added."""
        return self.initial_pose is not None

    def __len__(self) -> int:
        return len(self._stamps)

    def add_frame(
        self,
        stamp: float,
        odom: np.ndarray,
        odom_covariance: np.ndarray | None = None,
        gps: GpsLike | WorldFix | None = None,
        increment_covariance: np.ndarray | None = None,
    ) -> int | None:
        """Add a keyframe; return its key, or None while P0 is not yet known.

        ``odom`` (3,): ``[x, y, yaw]`` = T_odom_base as SE(2) (m, rad); ``odom_covariance`` (3, 3):
        the message's accumulated covariance in the odometry frame; ``increment_covariance`` (3, 3):
        body-frame covariance of the motion since the previous frame (e.g. from ``bevloc.vo``),
        which takes precedence; ``gps``: a fix in lat/lon (needs ``to_world``) or a ``WorldFix``.
        """
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise InvalidValueError(f"stamp: expected a finite time in s, got {stamp!r}")
        if self._prev_stamp is not None and stamp <= self._prev_stamp:
            raise InvalidValueError(
                f"stamp: frames must come in increasing time order, got {stamp} after {self._prev_stamp}"
            )
        frame = _Frame(stamp, self._check_odom(odom), None, None, None)
        if odom_covariance is not None:
            frame.odom_cov = as_covariance(odom_covariance, "odom_covariance", 3)
        if increment_covariance is not None:
            frame.inc_cov = as_covariance(increment_covariance, "increment_covariance", 3)
        if self._schedule.t0 is None:
            self._schedule.t0 = stamp
        frame.fix = self._project(stamp, gps)
        self._prev_stamp = stamp
        if self.initialized:
            self._append(frame)
            return len(self._stamps) - 1
        self._buffer.append(frame)
        fix = None if frame.fix is None or self._schedule.in_outage(stamp) else frame.fix
        if self._schedule.spec.kind == "none":
            fix = None
        p0 = self._finder.offer(stamp, frame.odom, fix)
        if p0 is None:
            if not self._finder.anchored:
                self._buffer.clear()
                self.n_dropped_frames += 1
            return None
        self._initialize(p0)
        return len(self._stamps) - 1

    def registration_due(self, stamp: float) -> bool:
        """Whether the matcher should run for the frame at ``stamp`` (configured rate, after P0)."""
        return self.initialized and self._rate.due(float(stamp))

    def _position_covariance(self, reg: Registration) -> np.ndarray:
        """(2, 2) m^2: a registration's position covariance with the floor (finite position checked)."""
        if not (math.isfinite(reg.x) and math.isfinite(reg.y)):
            raise InvalidValueError(f"registration: position must be finite, got ({reg.x}, {reg.y})")
        return as_covariance(reg.covariance, "registration.covariance", 2) + np.eye(2) * self.config.registration_sigma_floor_m**2

    def cross_check(self, regs: list[tuple[Registration, str]]) -> list[str | None]:
        """``gate.cross_check`` of one frame's (registration, source) pairs: for each, None or why
        it disagrees with another (pass it to ``add_registration`` as ``conflict``). Registrations
        the matcher refused take no part."""
        live = [r.accepted for r, _ in regs]
        return cross_check([np.array([r.x, r.y]) if ok else None for (r, _), ok in zip(regs, live)],
                           [self._position_covariance(r) if ok else None for (r, _), ok in zip(regs, live)],
                           [s or "another matcher" for _, s in regs], self.config.cross_check_threshold)

    def add_registration(self, reg: Registration, source: str = "", confirm_travel_m: float | None = None,
                         conflict: str | None = None) -> RegistrationRecord:
        """Gate a registration and, if it passes, add it as a world-frame position factor.

        ``source`` names the matcher that made it: each source has its own motion confirmation,
        over ``confirm_travel_m`` (None: ``FusionConfig.confirm_travel_m``); the gate is shared, so
        its reset counts refusals since a registration of any source was admitted. ``conflict``:
        the ``cross_check`` verdict of this frame's registrations; one that disagrees is refused
        ("conflict: ..."), its distance still counted in its source's innovation scale but not in
        the gate's refusals."""
        cfg = self.config
        self._rate.mark(float(reg.stamp))
        key = self._key_at(float(reg.stamp))

        def rec(key, ok, why, d2, cov=None):
            return self._record(reg, key, ok, why, d2, source, cov)
        if not reg.accepted:
            return rec(key, False, f"matcher: {reg.reason or 'rejected'}", None)
        cov = self._position_covariance(reg)
        yaw_sigma = None
        if cfg.use_registration_yaw and reg.yaw_variance is not None and math.isfinite(reg.yaw):
            if not (math.isfinite(reg.yaw_variance) and reg.yaw_variance >= 0.0):
                raise InvalidValueError(f"registration.yaw_variance: expected a finite value >= 0, got {reg.yaw_variance!r}")
            yaw_sigma = math.sqrt(reg.yaw_variance + cfg.registration_yaw_sigma_floor_rad**2)
        if key is None:
            return rec(None, False, f"no keyframe within {cfg.stamp_tolerance_s} s of stamp {reg.stamp}", None, cov)
        z = np.array([reg.x, reg.y])
        pose, marginal_body = self._predict(key)
        marginal = body_to_world_covariance(marginal_body, pose.theta())
        d2 = MahalanobisGate.distance2(z - np.array([pose.x(), pose.y()]), marginal[:2, :2] + cov)
        scale = self._scales.setdefault(source, InnovationScale(cfg.innovation_window or 0, cfg.innovation_max_scale))
        k = scale.scale()  # from its predecessors' distances (gate.InnovationScale)
        cov, yaw_sigma = cov * k, None if yaw_sigma is None else yaw_sigma * math.sqrt(k)
        scale.add(d2)
        if conflict is not None:
            return rec(key, False, f"conflict: {conflict}", d2, cov)
        if not self._gate.admit(d2):
            return rec(key, False, f"gate: mahalanobis^2 {d2:.2f} > {self._gate.threshold:.2f}", d2, cov)
        held = HeldRegistration(key, z, cov, float(reg.yaw), yaw_sigma, len(self.registrations))
        travel = cfg.confirm_travel_m if confirm_travel_m is None else confirm_travel_m
        confirm = self._confirms.setdefault(source, MotionConfirmation(travel, cfg.confirm_max_travel_m, cfg.confirm_threshold, cfg.confirm_odom_drift))
        if not confirm.travel_m:
            self._commit(held)
            return rec(key, True, "ok", d2, cov)
        agree = confirm.agreeing(held, self._travel, self._odom, self._odom_to_world())
        if not agree:
            confirm.hold(held)
            return rec(key, False, "held: no later registration has confirmed it yet", d2, cov)
        out = rec(key, True, "ok", d2, cov)
        self._commit(held)
        confirm.hold(held)
        for h in agree:
            if not h.confirmed:
                self._commit(h)
                r = self.registrations[h.record]
                self.registrations[h.record] = replace(r, accepted=True, reason="ok: confirmed later")
        return out

    def _commit(self, h: HeldRegistration) -> None:
        cfg = self.config
        self._add_factor(position_factor(h.key, h.z, h.cov, cfg.robust_kernel, cfg.robust_param))
        if h.yaw_sigma is not None and h.yaw_sigma > 0.0:
            self._add_factor(yaw_factor(h.key, h.yaw, h.yaw_sigma, cfg.robust_kernel, cfg.robust_param))
        h.confirmed = True

    def _odom_to_world(self) -> np.ndarray:
        """R(phi) (2, 2): the current estimate's heading minus the odometry's, at the newest keyframe."""
        latest = len(self._stamps) - 1
        phi = self._latest_pose.theta() - float(self._odom[latest][2])
        c, s = math.cos(phi), math.sin(phi)
        return np.array([[c, -s], [s, c]])

    # ----------------------------------------------------------------------------- outputs
    def estimate(self, key: int | None = None) -> Estimate | None:
        """The online (iSAM2) estimate of keyframe ``key`` (default: the latest), world frame.

        None before P0 is known (no GPS fix yet, or the GPS track is still too short). A keyframe
        that has left the online window answers with its estimate and covariance of then.
        """
        if not self._stamps:
            return None
        self._flush()
        k = len(self._stamps) - 1 if key is None else int(key)
        if not 0 <= k < len(self._stamps):
            raise InvalidValueError(f"key: expected 0 <= key < {len(self._stamps)}, got {key}")
        pose = self._latest_pose if k == len(self._stamps) - 1 else self._isam.calculateEstimatePose2(k)
        cov = body_to_world_covariance(self._isam.marginalCovariance(k), pose.theta())
        return Estimate(self._stamps[k], pose.x(), pose.y(), float(wrap_angle(pose.theta())), cov)

    def trajectory(self) -> np.ndarray:
        """(N, 4) online estimate of every keyframe: ``[stamp s, x m, y m, yaw rad]``."""
        self._flush()
        return self._as_array(self._isam.calculateEstimate())

    def stats(self) -> dict:
        """Counts for a run summary: keyframes, registrations by outcome, GPS factors, P0's source."""
        outcomes: dict[str, int] = {}
        for r in self.registrations:
            kind = "accepted" if r.accepted else r.reason.split(":", 1)[0].split(" ", 1)[0]
            outcomes[kind] = outcomes.get(kind, 0) + 1
        return {
            "keyframes": len(self._stamps),
            "dropped_frames": self.n_dropped_frames,
            "registrations": len(self.registrations),
            "registration_outcomes": outcomes,
            "gps_factors": self.n_gps_factors,
            "unconfirmed_registrations": sum(c.n_unconfirmed + c.pending() for c in self._confirms.values()),
            "gps_invalid": self.n_gps_invalid,
            "heading_source": None if self.initial_pose is None else self.initial_pose.heading_source,
            **self._isam.stats(),
        }

    def smooth(self, covariances: bool = True, max_iterations: int = 100) -> list[Estimate]:
        """Batch result: Levenberg-Marquardt over the whole graph, started from iSAM2's estimate.

        Covariances come from ``gtsam.Marginals`` (rotated into the world frame); with
        ``covariances=False`` they are NaN, which is much faster on long runs.
        """
        if not self._stamps:
            return []
        self._flush()
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(int(max_iterations))
        result = gtsam.LevenbergMarquardtOptimizer(self._all_factors, self._isam.calculateEstimate(), params).optimize()
        marginals = gtsam.Marginals(self._all_factors, result) if covariances else None
        out = []
        for k, stamp in enumerate(self._stamps):
            p = result.atPose2(k)
            cov = body_to_world_covariance(marginals.marginalCovariance(k), p.theta()) if marginals else np.full((3, 3), np.nan)
            out.append(Estimate(stamp, p.x(), p.y(), float(wrap_angle(p.theta())), cov))
        return out

    # ----------------------------------------------------------------------------- internals
    def _check_odom(self, odom: np.ndarray) -> np.ndarray:
        if odom is None:
            raise InvalidValueError("odom: every frame needs odometry; without an odometry topic use bevloc.vo")
        o = np.asarray(odom, dtype=np.float64)
        if o.shape != (3,):
            raise ShapeError(f"odom: expected shape (3,) [x, y, yaw], got {o.shape}")
        if not np.all(np.isfinite(o)):
            raise InvalidValueError(f"odom: expected finite [x, y, yaw], got {o.tolist()}")
        return o

    def _project(self, stamp: float, gps: GpsLike | WorldFix | None) -> WorldFix | None:
        if gps is None:
            return None
        if isinstance(gps, WorldFix):
            return WorldFix(gps.stamp, np.asarray(gps.xy, dtype=np.float64).reshape(2), as_covariance(gps.covariance, "gps.covariance", 2))
        if self.to_world is None:
            raise ConfigError("to_world: a lat/lon GPS fix was given but FusionGraph has no projection function")
        fix = gps_to_world(stamp, gps, self.to_world, self.config)
        if fix is None:
            self.n_gps_invalid += 1
        return fix

    def _initialize(self, p0: InitialPose) -> None:
        self.initial_pose = p0
        frames = [f for f in self._buffer if f.stamp >= p0.stamp]
        self.n_dropped_frames += len(self._buffer) - len(frames)
        self._buffer = []
        anchor = frames[0]
        self._stamps.append(anchor.stamp)
        self._odom.append(anchor.odom)
        self._travel.append(0.0)
        self._new_values.insert(0, gtsam.Pose2(p0.x, p0.y, p0.yaw))
        self._add_factor(position_factor(0, np.array([p0.x, p0.y]), p0.position_covariance))
        self._add_factor(yaw_factor(0, p0.yaw, p0.yaw_sigma))
        if self.config.initial_position is None and self._schedule.spec.kind != "none":
            self._schedule.use(anchor.stamp)  # P0's fix is the first one the schedule uses
        self._last = anchor
        self._latest_pose = gtsam.Pose2(p0.x, p0.y, p0.yaw)
        for f in frames[1:]:
            self._append(f)
        self._flush()

    def _append(self, f: _Frame) -> None:
        # iSAM2 gets one update per keyframe, one frame late (or when an output is read): the
        # newest keyframe may wait in _new_values so its registration joins the same update
        self._flush()
        prev = self._last
        k = len(self._stamps)
        inc = _pose(prev.odom).between(_pose(f.odom))
        cov = None
        if f.inc_cov is not None:  # plus the floor, so a zero covariance cannot make the factor singular
            cov = f.inc_cov + np.diag([self.config.odom_sigma_floor_m**2] * 2 + [self.config.odom_sigma_floor_rad**2])
        elif self.config.odom_covariance == "message" and f.odom_cov is not None and prev.odom_cov is not None:
            cov = message_increment_covariance(prev.odom_cov, f.odom_cov, float(prev.odom[2]), self.config)
        if cov is None:
            cov = configured_odometry_covariance(inc, self.config)
        self._add_factor(gtsam.BetweenFactorPose2(k - 1, k, inc, gtsam.noiseModel.Gaussian.Covariance(cov)))
        self._latest_pose = self._latest_pose.compose(inc)
        self._new_values.insert(k, self._latest_pose)
        self._stamps.append(f.stamp)
        self._odom.append(f.odom)
        self._travel.append(self._travel[-1] + math.hypot(inc.x(), inc.y()))
        if f.fix is not None and self._schedule.use(f.stamp):
            self._add_factor(position_factor(k, f.fix.xy, f.fix.covariance))
            self.n_gps_factors += 1
        self._last = f
        self._pending_odometry = (inc, cov)

    def _add_factor(self, factor) -> None:
        self._new_factors.add(factor)
        self._all_factors.add(factor)

    def _flush(self) -> None:
        if self._new_factors.size() == 0 and self._new_values.size() == 0:
            return
        self._isam.update(self._new_factors, self._new_values)
        for _ in range(self.config.isam.extra_updates):
            self._isam.update()
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._latest_pose = self._isam.calculateEstimatePose2(len(self._stamps) - 1)

    def _predict(self, key: int) -> tuple[gtsam.Pose2, np.ndarray]:
        """Estimate and body-frame marginal covariance (3, 3) of keyframe ``key``.

        When ``key`` is the newest keyframe and not yet in iSAM2, both are predicted from its
        predecessor through the odometry increment (saving an iSAM2 update): with gtsam's right
        perturbation, ``x_k = x_{k-1} inc`` gives ``Sigma_k = Ad(inc^-1) Sigma_{k-1} Ad(inc^-1)^T + Q``.
        """
        if key == len(self._stamps) - 1 and key > 0 and self._new_values.exists(key) and not self._new_values.exists(key - 1):
            inc, q = self._pending_odometry
            ad = inc.inverse().AdjointMap()
            return self._latest_pose, ad @ self._isam.marginalCovariance(key - 1) @ ad.T + q
        self._flush()
        pose = self._latest_pose if key == len(self._stamps) - 1 else self._isam.calculateEstimatePose2(key)
        return pose, self._isam.marginalCovariance(key)

    def _key_at(self, stamp: float) -> int | None:
        if not self._stamps:
            return None
        i = bisect.bisect_left(self._stamps, stamp)
        best = min((j for j in (i - 1, i) if 0 <= j < len(self._stamps)), key=lambda j: abs(self._stamps[j] - stamp))
        return best if abs(self._stamps[best] - stamp) <= self.config.stamp_tolerance_s else None

    def _record(self, reg: Registration, key, accepted: bool, reason: str, d2, source: str = "", cov=None) -> RegistrationRecord:
        c = None if cov is None else (float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1]))
        rec = RegistrationRecord(float(reg.stamp), key, float(reg.x), float(reg.y), accepted, reason, d2, source, c)
        self.registrations.append(rec)
        return rec

    def _as_array(self, values: gtsam.Values) -> np.ndarray:
        out = np.empty((len(self._stamps), 4))
        for k, stamp in enumerate(self._stamps):
            p = values.atPose2(k)
            out[k] = (stamp, p.x(), p.y(), float(wrap_angle(p.theta())))
        return out
