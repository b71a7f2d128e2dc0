"""Pooling per-trajectory numbers into a world's tables, and the issue's targets.

* Fine RMSE: one true RMSE over every accepted registration of the world (all trajectories pooled).
* NEES: pooled over the same registrations, with the matcher's covariance (``nees``) and with the
  covariance the factor graph actually uses, the matcher's plus ``registration_sigma_floor_m``^2 I
  (``nees_fused``); on the observed axes only (``metrics.nees_observed``).
* APE RMSE: pooled exactly, ``sqrt(sum_i n_i rmse_i^2 / sum_i n_i)`` over trajectories with n_i
  matched poses. RPE RMSE: the mean over the trajectories where the distance fits (evo's RPE
  pairs are not reported per trajectory, so no exact pooling).
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import CHI2_2DOF_95, fine_rmse, nees_observed, nees_summary
from .runs import RegistrationSet

__all__ = ["registration_stats", "trajectory_stats", "check_targets", "heldout_loss", "nees_values"]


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


def check_targets(world: dict, semi: str, first: str) -> dict:
    """The issue's targets for every learned method of a world's results (value, target, met)."""
    out: dict = {}
    rec = world.get("recall", {})
    classical_r1 = rec.get("classical", {}).get("recall", {}).get("1", math.nan)
    odo = world.get("trajectory", {}).get("odometry", {}).get(first, {}).get("ape_rmse_m", math.nan)
    for name, r in rec.items():
        if name.startswith("classical"):
            continue
        fine = world.get("registration", {}).get(name, {})
        ape_first = world.get("trajectory", {}).get(name, {}).get(first, {}).get("ape_rmse_m", math.nan)
        r1, r10 = r["recall"].get("1", math.nan), r["recall"].get("10", math.nan)
        t = {
            "recall@1 / classical recall@1 >= 3": (_ratio(r1, classical_r1), 3.0),
            "recall@10 >= 0.9": (r10, 0.9),
            "APE (GPS first only) / odometry APE <= 0.2": (_ratio(ape_first, odo), 0.2),
            "fine RMSE <= 3 m": (fine.get("fine_rmse_m", math.nan), 3.0),
            "NEES mean in [1, 4]": (fine.get("nees_fused_mean", math.nan), (1.0, 4.0)),
            "NEES share inside the 95 % bound >= 0.9": (fine.get("nees_fused_inside_95", math.nan), 0.9),
        }
        res = {}
        for label, (v, target) in t.items():
            if isinstance(target, tuple):
                met = bool(math.isfinite(v) and target[0] <= v <= target[1])
            elif "<=" in label:
                met = bool(math.isfinite(v) and v <= target)
            else:
                met = bool(math.isfinite(v) and v >= target)
            res[label] = {"value": v, "target": list(target) if isinstance(target, tuple) else target, "met": met}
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
