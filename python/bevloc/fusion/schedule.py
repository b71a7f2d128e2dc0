"""When GPS fixes and registrations enter the graph.

``--gps`` takes ``first`` (the first fix only, for P0), ``none`` (never), ``all`` (every fix) or
``every:SECONDS`` (one fix per period: the paper's semi-open loop uses 10 s). Outage intervals
(``"60-120,300-360"``, seconds since the first frame) drop every fix inside them, whatever the mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError

__all__ = ["GpsModeSpec", "parse_gps_mode", "parse_outages", "GpsSchedule", "RateLimiter"]

_KINDS = ("first", "none", "all", "every")


@dataclass(frozen=True)
class GpsModeSpec:
    """A parsed ``--gps`` value."""

    kind: str  #: "first", "none", "all" or "every"
    period_s: float | None = None  #: seconds between used fixes (only for "every")


def parse_gps_mode(text: str) -> GpsModeSpec:
    """Parse ``first | none | all | every:SECONDS``; raise ``ConfigError`` naming ``gps_mode``."""
    if not isinstance(text, str):
        raise ConfigError(f"gps_mode: expected a string like 'every:10', got {text!r}")
    t = text.strip().lower()
    if t in ("first", "none", "all"):
        return GpsModeSpec(t)
    if t.startswith("every:"):
        try:
            period = float(t.split(":", 1)[1])
        except ValueError:
            period = float("nan")
        if not (math.isfinite(period) and period > 0.0):
            raise ConfigError(f"gps_mode: 'every:SECONDS' needs a positive number of seconds, got {text!r}")
        return GpsModeSpec("every", period)
    raise ConfigError(f"gps_mode: expected one of first, none, all, every:SECONDS; got {text!r}")


def parse_outages(text: str) -> tuple[tuple[float, float], ...]:
    """Parse ``"A-B,C-D"`` (seconds since the first frame) into sorted ``((A, B), (C, D))``."""
    if text is None or not text.strip():
        return ()
    out: list[tuple[float, float]] = []
    for part in text.split(","):
        pieces = part.strip().split("-")
        try:
            if len(pieces) != 2:
                raise ValueError
            a, b = float(pieces[0]), float(pieces[1])
        except ValueError:
            raise ConfigError(f"gps_outages: expected 'START-END[,START-END...]' in seconds, got {part.strip()!r}") from None
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ConfigError(f"gps_outages: interval {part.strip()!r} must have finite START < END")
        out.append((a, b))
    return tuple(sorted(out))


class GpsSchedule:
    """Decides, fix by fix, which GPS fixes become factors.

    ``t0`` is the stamp of the first frame; outage intervals are relative to it. The fix used
    for P0 is always taken (it *is* the prior) unless the mode is ``none``.
    """

    def __init__(self, mode: str | GpsModeSpec, outages: tuple[tuple[float, float], ...] = ()) -> None:
        self.spec = mode if isinstance(mode, GpsModeSpec) else parse_gps_mode(mode)
        self.outages = tuple(sorted(outages))
        self.t0: float | None = None
        self._last_used: float | None = None
        self.n_used = 0
        self.n_skipped = 0

    def in_outage(self, stamp: float) -> bool:
        """True when ``stamp`` (absolute s) lies in a configured outage (needs ``t0`` set)."""
        if self.t0 is None:
            return False
        rel = stamp - self.t0
        return any(a <= rel < b for a, b in self.outages)

    def use(self, stamp: float) -> bool:
        """Whether the fix at ``stamp`` (absolute s) is used; records the decision."""
        if self.t0 is None:
            self.t0 = stamp
        ok = self._decide(stamp)
        if ok:
            self._last_used = stamp
            self.n_used += 1
        else:
            self.n_skipped += 1
        return ok

    def _decide(self, stamp: float) -> bool:
        kind = self.spec.kind
        if kind == "none" or self.in_outage(stamp):
            return False
        if self._last_used is None:
            return True  # the first usable fix (P0's prior in "first" mode)
        if kind == "first":
            return False
        if kind == "all":
            return True
        assert self.spec.period_s is not None
        # a 1 ms slack so a 10 Hz stream does not drift a frame late on float round-off
        return stamp - self._last_used >= self.spec.period_s - 1e-3


class RateLimiter:
    """Lets an event through at most ``rate_hz`` times per second (registrations, paper: 5 Hz).

    A stamp passes when at least 90 % of the period has elapsed since the last one that passed,
    so a 10 Hz camera with jittery stamps still yields every second frame at 5 Hz.
    """

    def __init__(self, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ConfigError(f"registration_rate_hz: expected > 0, got {rate_hz!r}")
        self.period_s = 1.0 / rate_hz
        self._last: float | None = None

    def due(self, stamp: float) -> bool:
        """True if an event at ``stamp`` (s) is due; does not record it (see :meth:`mark`)."""
        return self._last is None or stamp - self._last >= 0.9 * self.period_s or stamp < self._last

    def mark(self, stamp: float) -> None:
        """Record that an event happened at ``stamp`` (s)."""
        self._last = stamp
