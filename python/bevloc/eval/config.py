"""What ``bevloc eval`` measures: settings, methods and the metric parameters."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..fusion.schedule import parse_gps_mode

__all__ = ["EvalConfig", "Method", "SETTINGS", "WORLDS"]

#: localization settings -> the fusion's ``gps_mode``: the paper's semi-open loop (a fix every
#: 10 s) and GPS only at the start (the initial pose)
SETTINGS: dict[str, str] = {"semi_open_loop": "every:10", "gps_first_only": "first"}

#: world key in ``splits.json`` -> name used in outputs
WORLDS: dict[str, str] = {"world": "test", "heldout": "heldout"}


@dataclass(frozen=True)
class Method:
    """One localization method compared: the classical RGB registration or a learned checkpoint."""

    name: str  #: label in tables and the run folder name (``classical``, ``bevloc``, ``ckpt-<stem>``)
    checkpoint: Path | None = None  #: the model's checkpoint; None for the classical baseline

    @property
    def learned(self) -> bool:
        return self.checkpoint is not None


@dataclass(frozen=True)
class EvalConfig:
    """Parameters of an evaluation (defaults: the paper's definitions)."""

    settings: dict[str, str] = field(default_factory=lambda: dict(SETTINGS))  #: setting -> gps_mode
    k_max: int = 10  #: recall@k for k = 1..k_max (paper: 1..10)
    #: local crop side in coarse cells for recall@k; the paper: S_crop / S_cell = 378 / 32 -> 11
    cells_per_axis: int = 11
    max_queries: int = 200  #: coarse-recall query windows per world, spread evenly over its test trajectories
    rpe_deltas_m: tuple[float, ...] = (10.0, 100.0)  #: RPE travelled distances, m
    max_frames: int | None = None  #: localize only the first frames of each bag (smoke runs)
    max_trajectories: int | None = None  #: only the first trajectories of each world's test split

    def __post_init__(self) -> None:
        if not self.settings:
            raise ConfigError("EvalConfig.settings: expected at least one setting")
        for mode in self.settings.values():
            parse_gps_mode(mode)
        if self.k_max < 1 or self.cells_per_axis < 1 or self.max_queries < 1:
            raise ConfigError(f"EvalConfig: k_max, cells_per_axis and max_queries must be >= 1, got {self.k_max}, {self.cells_per_axis}, {self.max_queries}")
        for name in ("max_frames", "max_trajectories"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ConfigError(f"EvalConfig.{name}: expected >= 1 or None, got {v}")
