"""Evaluation plots (PNG, atomic): recall@k curves, NEES calibration, trajectories over the map and
position error over time, one file per world (and per trajectory and setting for the last two)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..fusion import FusionConfig
from ..localize.plots import plot_trajectory
from ..maps import load_map
from ..trajectory import odom_in_world, read_tum
from .aggregate import nees_values
from .data import EvalWorld
from .metrics import CHI2_2DOF_95
from .runs import gt_at, read_registrations, run_dir

__all__ = ["plot_all", "plot_recall", "plot_nees_calibration", "plot_errors"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: method colours (odometry keeps the localize plots' orange, the ground truth white)
METHOD_COLOURS = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "tab:olive"]


def _method_cycle():
    import matplotlib
    from cycler import cycler

    return matplotlib.rc_context({"axes.prop_cycle": cycler(color=METHOD_COLOURS)})


def _save(fig, path: Path) -> Path:
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    _plt().close(fig)
    return Path(path)


def plot_recall(path: Path, recall: dict, title: str) -> Path:
    """recall: {method: {"recall": {"k": value}}} -> recall@k (%) against k."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name, r in recall.items():
        ks = sorted(int(k) for k in r["recall"])
        ax.plot(ks, [100 * (r["recall"][str(k)] or 0.0) for k in ks], marker="o", label=name)
    ax.set(xlabel="k", ylabel="recall@k (%)", ylim=(-3, 103), title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_nees_calibration(path: Path, nees_by_method: dict[str, np.ndarray], title: str) -> Path:
    """Empirical share of NEES <= the chi2(2) quantile against its nominal probability, and the
    NEES histogram against the chi2(2) density (exp(-x/2)/2)."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    p = np.linspace(0.01, 0.99, 99)
    q = -2.0 * np.log1p(-p)  # chi2(2) quantiles
    a.plot([0, 1], [0, 1], "k--", lw=1, label="consistent")
    edges = np.linspace(0, 20, 41)
    for name, v in nees_by_method.items():
        if len(v):
            a.plot(p, [(v <= x).mean() for x in q], label=f"{name} (n={len(v)})")
            b.hist(np.clip(v, 0, 20), bins=edges, density=True, histtype="step", label=name)
    x = np.linspace(0, 20, 200)
    b.plot(x, 0.5 * np.exp(-x / 2), "k--", lw=1, label="chi2(2)")
    b.axvline(CHI2_2DOF_95, color="grey", lw=1, ls=":")
    a.set(xlabel="nominal coverage", ylabel="empirical coverage", title=title)
    b.set(xlabel="NEES (clipped at 20)", ylabel="density", title="NEES histogram")
    a.legend(fontsize=8)
    b.legend(fontsize=8)
    return _save(fig, path)


def plot_errors(path: Path, errors: dict[str, tuple[np.ndarray, np.ndarray]], title: str) -> Path:
    """errors: {label: (t [N] s, position error [N] m)} -> error over time."""
    plt = _plt()
    with _method_cycle():
        fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, (t, e) in errors.items():
        kw = {"color": "orange"} if name == "odometry" else {}
        ax.plot(t - t[0] if len(t) else t, e, label=name, lw=1.2, **kw)
    ax.set(xlabel="time since start (s)", ylabel="position error (m)", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _odometry_track(csv_path: Path) -> tuple[np.ndarray, np.ndarray]:
    with csv_path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["stamp"]) for r in rows])
    est = np.array([[float(r[k]) for k in ("x", "y", "yaw")] for r in rows])
    odom = np.array([[float(r[k]) for k in ("odom_x", "odom_y", "odom_yaw")] for r in rows])
    return t, odom_in_world(odom, est[0], odom[0])[:, :2]


def plot_all(results: dict, worlds: list[EvalWorld], out: Path) -> list[Path]:
    """Every plot of an evaluation into ``out``/plots/; returns the paths."""
    pdir = Path(out) / "plots"
    paths: list[Path] = []
    methods = [m["name"] for m in results["methods"]]
    settings = list(results["settings"])
    for w in worlds:
        wr = results["worlds"][w.name]
        if wr["recall"]:
            paths.append(plot_recall(pdir / f"recall_{w.name}.png", wr["recall"], f"coarse recall@k, {w.name} world"))
        nees = {}
        for m in methods:
            sets = [read_registrations(run_dir(out, w.name, t.name, m, settings[0]) / "trajectory.csv", read_tum(t.gt))
                    for t in w.trajectories if "error" not in wr["runs"][t.name][m][settings[0]]]
            nees[m] = nees_values(sets, FusionConfig().registration_sigma_floor_m)
        if methods:
            paths.append(plot_nees_calibration(pdir / f"nees_{w.name}.png", nees, f"registration NEES, {w.name} world ({settings[0]})"))
        amap = load_map(w.map_tif)
        for t in w.trajectories:
            gt = read_tum(t.gt)
            for s in settings:
                tracks = {"ground truth": gt[:, 1:3]}
                errs = {}
                for m in methods:
                    if "error" in wr["runs"][t.name][m][s]:
                        continue
                    d = run_dir(out, w.name, t.name, m, s)
                    est = read_tum(d / "trajectory.tum")
                    if "odometry" not in tracks:
                        to, xo = _odometry_track(d / "trajectory.csv")
                        tracks["odometry"] = xo
                        g, ok = gt_at(to, gt)
                        errs["odometry"] = (to[ok], np.hypot(*(xo[ok] - g[ok]).T))
                    tracks[m] = est[:, 1:3]
                    g, ok = gt_at(est[:, 0], gt)
                    errs[m] = (est[ok, 0], np.hypot(*(est[ok, 1:3] - g[ok]).T))
                if len(tracks) == 1:
                    continue  # every run of this trajectory and setting failed
                with _method_cycle():
                    paths.append(plot_trajectory(pdir / f"trajectory_{w.name}_{t.name}_{s}.png", amap, tracks))
                paths.append(plot_errors(pdir / f"error_{w.name}_{t.name}_{s}.png", errs, f"{w.name}/{t.name}, {s}"))
    return paths
