"""Pooling per-trajectory numbers into a world's tables, and checking targets on them.

* Fine RMSE: one true RMSE over every accepted registration of the world (all trajectories pooled).
* NEES: pooled over the same registrations, with the matcher's covariance (``nees``) and with the
  covariance the factor graph actually uses, the matcher's plus ``registration_sigma_floor_m``^2 I
  (``nees_fused``); on the observed axes only (``metrics.nees_observed``).
* APE RMSE: pooled exactly, ``sqrt(sum_i n_i rmse_i^2 / sum_i n_i)`` over trajectories with n_i
  matched poses. RPE RMSE: the mean over the trajectories where the distance fits (evo's RPE
  pairs are not reported per trajectory, so no exact pooling).
* Targets: data, not code: ``Target(label, metric, op, bound)`` records, passed in or read from a
  YAML/JSON file (``read_targets``; ``bevloc eval --targets FILE``); the package ships none (the
  project's are in the repository's ``tools/eval_targets.yaml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .metrics import CHI2_2DOF_95, fine_rmse, nees_observed, nees_summary
from .runs import RegistrationSet

__all__ = ["registration_stats", "trajectory_stats", "TARGET_OPS", "Target", "read_targets", "target_value", "check_targets",
           "heldout_loss", "nees_values"]


def nees_values(sets: list[RegistrationSet], floor_m: float = 0.0) -> np.ndarray:
    """Pooled NEES [A] of accepted registrations with ``floor_m``^2 added to each axis's variance,
    on their observed axes (chi2(2) scale); registrations without a finite covariance or with no
    observed axis are left out."""
    vals = []
    for s in sets:
        if not len(s.xy):
            continue
        unobs = s.unobserved if s.unobserved is not None else np.zeros(len(s.xy), dtype=np.int64)
        ok = np.isfinite(s.cov).all(axis=(1, 2)) & (unobs < 2)
        if ok.any():
            vals.append(nees_observed(s.xy[ok], s.cov[ok] + np.eye(2)[None] * floor_m**2, s.gt_xy[ok], unobs[ok]))
    return np.concatenate(vals) if vals else np.zeros(0)


def registration_stats(sets: list[RegistrationSet], floor_m: float) -> dict:
    """Fine RMSE, acceptance and NEES of the registrations of a world's runs of one method."""
    tried = sum(s.tried for s in sets)
    accepted = sum(s.accepted for s in sets)
    xy = np.concatenate([s.xy for s in sets]) if sets else np.zeros((0, 2))
    g = np.concatenate([s.gt_xy for s in sets]) if sets else np.zeros((0, 2))
    raw, fused = nees_summary(nees_values(sets)), nees_summary(nees_values(sets, floor_m))
    return {
        "fine_rmse_m": fine_rmse(xy, g), "registrations_tried": tried, "registrations_accepted": accepted,
        "acceptance_rate": accepted / tried if tried else math.nan, "registrations_scored": int(len(xy)),
        "nees_mean": raw.mean, "nees_inside_95": raw.inside_95, "nees_count": raw.count,
        "nees_fused_mean": fused.mean, "nees_fused_inside_95": fused.inside_95,
        "nees_bound_95": CHI2_2DOF_95, "fusion_sigma_floor_m": floor_m,
    }


def trajectory_stats(metrics: list[dict]) -> dict:
    """Pool ``trajectory_errors`` dicts of a world's trajectories (module docstring)."""
    out: dict = {}
    if not metrics:
        return out
    n = np.array([m.get("matched_poses", 0) for m in metrics], dtype=np.float64)
    ape = np.array([m["ape_rmse"] for m in metrics], dtype=np.float64)
    ok = np.isfinite(ape) & (n > 0)
    out["ape_rmse_m"] = float(np.sqrt(np.sum(n[ok] * ape[ok] ** 2) / np.sum(n[ok]))) if ok.any() else math.nan
    out["matched_poses"] = int(n.sum())
    for key in sorted({k for m in metrics for k in m if k.startswith("rpe_")}):
        v = np.array([m.get(key, math.nan) for m in metrics], dtype=np.float64)
        out[key.replace("_rmse", "_rmse_m")] = float(np.nanmean(v)) if np.isfinite(v).any() else math.nan
    return out


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


#: the comparison operators a ``Target`` can use; ``in``: ``lo <= value <= hi``
TARGET_OPS = ("<=", ">=", "in")


@dataclass(frozen=True)
class Target:
    """One target on a learned method's results: ``metric op bound`` (``target_value`` says how
    a metric name is read: ``recall@K``, ``recall@K/classical``, ``ape_first/odometry``,
    ``ape_semi/odometry`` or a key of ``registration_stats``, e.g. ``fine_rmse_m``)."""

    label: str  #: the name shown in results.json / results.md (free text, never parsed)
    metric: str  #: which quantity is compared
    op: str  #: one of TARGET_OPS
    bound: float | tuple[float, float]  #: the limit; a (lo, hi) pair for ``in``

    def __post_init__(self) -> None:
        if self.op not in TARGET_OPS:
            raise ConfigError(f"target {self.label!r}: op must be one of {', '.join(TARGET_OPS)}, got {self.op!r}")
        pair = isinstance(self.bound, tuple | list)
        if (self.op == "in") != pair or (pair and len(self.bound) != 2):
            raise ConfigError(f"target {self.label!r}: op 'in' takes a [lo, hi] bound, '<=' and '>=' one number; got {self.op!r} {self.bound!r}")
        if pair:
            object.__setattr__(self, "bound", (float(self.bound[0]), float(self.bound[1])))

    def met(self, value: float) -> bool:
        """Whether a finite ``value`` satisfies the target (NaN never does)."""
        if not math.isfinite(value):
            return False
        if self.op == "in":
            return self.bound[0] <= value <= self.bound[1]
        return value <= self.bound if self.op == "<=" else value >= self.bound


def read_targets(path: str | Path) -> tuple[Target, ...]:
    """The targets of a YAML/JSON file ``{targets: [{label, metric, op, bound}, ...]}``."""
    from ..config import from_dict, read_mapping

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--targets: no such file {p}")
    doc = read_mapping(p.read_text(), f"--targets: {p}", json_format=p.suffix == ".json")
    if set(doc) != {"targets"} or not isinstance(doc["targets"], list):
        raise ConfigError(f"--targets: {p} must hold one key, 'targets', with a list of {{label, metric, op, bound}}")
    return tuple(from_dict(Target, t, f"targets[{k}]") for k, t in enumerate(doc["targets"]))


def target_value(world: dict, method: str, metric: str, semi: str, first: str) -> float:
    """The value of ``metric`` (see ``Target``) for ``method`` in a world's results; NaN when the
    world lacks it."""
    rec = world.get("recall", {})
    traj = world.get("trajectory", {})
    if metric.startswith("recall@"):
        k, _, over = metric[len("recall@"):].partition("/")
        r = rec.get(method, {}).get("recall", {}).get(k, math.nan)
        if not over:
            return r
        if over != "classical":
            raise ConfigError(f"target metric {metric!r}: recall is compared only to 'classical'")
        return _ratio(r, rec.get("classical", {}).get("recall", {}).get(k, math.nan))
    settings = {"ape_first/odometry": first, "ape_semi/odometry": semi}
    if metric in settings:
        s = settings[metric]
        return _ratio(traj.get(method, {}).get(s, {}).get("ape_rmse_m", math.nan), traj.get("odometry", {}).get(s, {}).get("ape_rmse_m", math.nan))
    return float(world.get("registration", {}).get(method, {}).get(metric, math.nan))


def check_targets(world: dict, semi: str, first: str, targets: tuple[Target, ...] | list[Target]) -> dict:
    """``targets`` checked for every learned method of a world's results: per method, per target
    label, its value, bound, operator and whether it is met."""
    out: dict = {}
    for name in world.get("recall", {}):
        if name.startswith("classical"):
            continue
        res = {}
        for t in targets:
            v = target_value(world, name, t.metric, semi, first)
            res[t.label] = {"value": v, "op": t.op, "target": list(t.bound) if isinstance(t.bound, tuple) else t.bound, "met": t.met(v)}
        out[name] = res
    return out


def heldout_loss(test: dict, held: dict, semi: str, first: str) -> dict:
    """Per learned method: held-out minus test recall@1/@10, and held-out / test fine RMSE and APE."""
    out: dict = {}
    for name, r in held.get("recall", {}).items():
        rt = test.get("recall", {}).get(name)
        if rt is None:
            continue
        d = {f"recall@{k} held-out - test": r["recall"].get(k, math.nan) - rt["recall"].get(k, math.nan) for k in ("1", "10")}
        if name not in test.get("registration", {}) or name not in held.get("registration", {}):
            out[name] = d  # a recall-only row (no localization runs)
            continue
        ft, fh = test["registration"][name], held["registration"][name]
        d["fine RMSE held-out / test"] = _ratio(fh.get("fine_rmse_m", math.nan), ft.get("fine_rmse_m", math.nan))
        for s in (semi, first):
            a_t = test.get("trajectory", {}).get(name, {}).get(s, {}).get("ape_rmse_m", math.nan)
            a_h = held.get("trajectory", {}).get(name, {}).get(s, {}).get("ape_rmse_m", math.nan)
            d[f"APE ({s}) held-out / test"] = _ratio(a_h, a_t)
        out[name] = d
    return out
