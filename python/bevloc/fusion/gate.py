"""What a registration must pass before it becomes a factor: the Mahalanobis gate against the
prediction, and the motion confirmation of held registrations (both beyond the paper).

Gate: a registration ``z`` (covariance ``C``) at a keyframe predicted at ``p`` (marginal ``P``)
passes when ``d^2 = (z - p)^T (P + C)^-1 (z - p)`` stays below the chi-square threshold. After
``gate_reset_after`` consecutive refusals the next one is admitted whatever its distance (the
robust kernel then decides), so a track that is off by more than the gate can recover.

Innovation scale (per source): the squared distances ``d^2`` of a calibrated matcher's
registrations average 2 (chi-square, 2 dof); the mean over its last ``window`` gated
registrations, over 2, clipped to [1, ``max_scale``], scales its next covariance ``C`` before the
factor is made (the gate itself uses ``C`` unscaled). A matcher whose registrations keep
disagreeing with the estimate (overconfident, or wrong) is trusted less, one that agrees is used as
it reports itself; no ground truth is involved.

Motion confirmation: registration ``i`` (position ``z_i``, covariance ``C_i``, at keyframe ``i``)
and a later ``j`` agree when ``r = (z_j - z_i) - R(phi) (o_j - o_i)`` passes a chi-square test with
``C_i + C_j + (drift * travel)^2 I``, where ``o`` are the odometry positions and ``phi`` the current
estimate's heading minus the odometry's (the odometry-to-world rotation). Pairs are compared only
when the robot travelled ``confirm_travel_m`` to ``confirm_max_travel_m`` between them, so that a
registration stuck on one place of the map cannot agree with its own repetitions.

Cross-check (several matchers registering one frame, the combined mode): registrations ``a`` and
``b`` of the same keyframe disagree when ``(z_a - z_b)^T (C_a + C_b)^-1 (z_a - z_b)`` exceeds a
chi-square 2-dof bound (``C`` with the floor, before any innovation scaling). They cannot both be
right, and which one is wrong is unknown at run time, so neither becomes a factor.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["HeldRegistration", "InnovationScale", "MahalanobisGate", "MotionConfirmation", "RegistrationRecord", "cross_check"]


@dataclass(frozen=True)
class RegistrationRecord:
    """What the graph did with one registration."""

    stamp: float  #: s
    key: int | None  #: the keyframe it was attached to (None when it found none)
    x: float  #: world m
    y: float  #: world m
    accepted: bool  #: True when it became a factor
    reason: str  #: "ok", or why it was refused ("matcher: ...", "gate: ...", ...)
    mahalanobis2: float | None  #: squared Mahalanobis distance to the prediction (None if not computed)
    source: str = ""  #: the matcher that made it ("classical", "learned"; "" when the caller named none)
    #: (xx, xy, yy) m^2: the position covariance its factor has (the matcher's plus the floor), or
    #: None when it was refused before the gate
    covariance: tuple[float, float, float] | None = None


class MahalanobisGate:
    """The gate with its reset counter: ``admit(d2)`` for each gated registration, in order.

    ``threshold``: the largest squared distance admitted (None: no gate); ``reset_after``: admit the
    next registration after this many consecutive refusals (0: never)."""

    def __init__(self, threshold: float | None, reset_after: int) -> None:
        self.threshold = threshold
        self.reset_after = int(reset_after)
        self.consecutive = 0  #: refusals since the last admitted registration

    @staticmethod
    def distance2(innovation: np.ndarray, covariance: np.ndarray) -> float:
        """Squared Mahalanobis distance ``nu^T S^-1 nu`` of an innovation (2,) under ``S`` (2, 2)."""
        return float(innovation @ np.linalg.solve(covariance, innovation))

    def admit(self, d2: float) -> bool:
        """Whether a registration at squared distance ``d2`` passes (updates the counter)."""
        if self.threshold is not None and d2 > self.threshold:
            if self.reset_after == 0 or self.consecutive < self.reset_after:
                self.consecutive += 1
                return False
        self.consecutive = 0
        return True


class InnovationScale:
    """The covariance scale of one source: ``scale()`` for its next registration, ``add(d2)`` for
    each of its registrations that reached the gate (module doc)."""

    def __init__(self, window: int, max_scale: float) -> None:
        self.window = int(window)
        self.max_scale = float(max_scale)
        self._d2: deque[float] = deque(maxlen=max(self.window, 1))

    def add(self, d2: float) -> None:
        if self.window:
            self._d2.append(float(d2))

    def scale(self) -> float:
        """max(1, min(max_scale, mean d^2 / 2)) over the window (1 before any, or when off)."""
        if not self.window or not self._d2:
            return 1.0
        return float(min(self.max_scale, max(1.0, sum(self._d2) / len(self._d2) / 2.0)))


@dataclass
class HeldRegistration:
    """A registration that passed the gate, with what the confirmation test and its factors need."""

    key: int
    z: np.ndarray  #: (2,) world m
    cov: np.ndarray  #: (2, 2) with the floor
    yaw: float
    yaw_sigma: float | None
    record: int  #: index into FusionGraph.registrations
    confirmed: bool = False


class MotionConfirmation:
    """The registrations held for confirmation and the agreement test (module doc)."""

    def __init__(self, travel_m: float | None, max_travel_m: float, threshold: float, odom_drift: float) -> None:
        self.travel_m = travel_m
        self.max_travel_m = max_travel_m
        self.threshold = threshold
        self.odom_drift = odom_drift
        self.held: list[HeldRegistration] = []  #: gated registrations within ``max_travel_m`` of the newest
        self.n_unconfirmed = 0  #: held registrations dropped unconfirmed

    def pending(self) -> int:
        """Held registrations not (yet) confirmed."""
        return sum(not h.confirmed for h in self.held)

    def hold(self, h: HeldRegistration) -> None:
        """Keep ``h`` to be compared with later registrations."""
        self.held.append(h)

    def agreeing(self, new: HeldRegistration, travel: Sequence[float], odom: Sequence[np.ndarray],
                 odom_to_world: np.ndarray) -> list[HeldRegistration]:
        """The held registrations ``new`` agrees with; drops, and counts, the unconfirmed ones too far
        back to be compared any more. ``travel[k]``: odometry path length to keyframe ``k`` (m);
        ``odom[k]``: its odometry pose (3,); ``odom_to_world``: the rotation R(phi) (2, 2)."""
        t_new = travel[new.key]
        keep = []
        for h in self.held:
            if t_new - travel[h.key] > self.max_travel_m:
                self.n_unconfirmed += 0 if h.confirmed else 1
            else:
                keep.append(h)
        self.held = keep
        out = []
        for h in self.held:
            dist = t_new - travel[h.key]
            if dist < self.travel_m:
                continue
            r = (new.z - h.z) - odom_to_world @ (odom[new.key][:2] - odom[h.key][:2])
            S = new.cov + h.cov + np.eye(2) * (self.odom_drift * dist) ** 2
            if float(r @ np.linalg.solve(S, r)) <= self.threshold:
                out.append(h)
        return out


def cross_check(positions: Sequence[np.ndarray | None], covariances: Sequence[np.ndarray | None], names: Sequence[str],
                threshold: float | None) -> list[str | None]:
    """The cross-check of one frame's registrations (module doc): for each, None, or why it
    disagrees with another. ``positions[i]`` (2,) world m and ``covariances[i]`` (2, 2) m^2 (with
    the floor) of registration ``i`` made by matcher ``names[i]``; None for one the matcher
    refused (it takes no part). ``threshold``: the largest squared distance of two that agree
    (None: no check)."""
    out: list[str | None] = [None] * len(positions)
    if threshold is None:
        return out
    live = [i for i, z in enumerate(positions) if z is not None and covariances[i] is not None]
    for n, i in enumerate(live):
        for j in live[n + 1:]:
            r = np.asarray(positions[i], dtype=np.float64) - np.asarray(positions[j], dtype=np.float64)
            d2 = MahalanobisGate.distance2(r, np.asarray(covariances[i]) + np.asarray(covariances[j]))
            if d2 > threshold:
                sep = float(np.hypot(*r))
                for a, b in ((i, j), (j, i)):
                    out[a] = out[a] or f"disagrees with {names[b]} by {sep:.1f} m (mahalanobis^2 {d2:.2f} > {threshold:.2f})"
    return out
