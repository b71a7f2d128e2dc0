"""The paper's two tables (and the extra checks) as Markdown, from ``results.json``'s content.

Table 1: coarse recall@1/3/5/10 (%) per method. Table 2: fine RMSE of accepted registrations (m,
semi-open loop), acceptance, NEES, and the trajectory error (APE RMSE, RPE RMSE per 10 m and per
100 m, m) per setting, odometry only included. The Markdown is also what the terminal shows.
"""

from __future__ import annotations

import math

__all__ = ["render_markdown", "recall_table", "error_table"]


def _num(v, fmt: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _pct(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:.1f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def recall_table(world: dict, ks: tuple[str, ...] = ("1", "3", "5", "10")) -> str:
    rows = []
    for name, r in world.get("recall", {}).items():
        label = name.replace("classical", "classical RGB registration", 1) if name.startswith("classical") else name
        rows.append([label, *(_pct(r["recall"].get(k)) for k in ks), str(r["queries"]), str(r["uncovered"])])
    return _table(["method", *(f"R@{k} (%)" for k in ks), "queries", "uncovered"], rows)


def error_table(world: dict, settings: list[str]) -> str:
    header = ["method", "fine RMSE (m)", "accepted / tried", "NEES mean", "NEES in 95 % (%)"]
    for s in settings:
        header += [f"APE {s} (m)", f"RPE/10 m {s} (m)", f"RPE/100 m {s} (m)"]
    rows = []
    traj = world.get("trajectory", {})
    for name, by_s in traj.items():
        reg = world.get("registration", {}).get(name)
        if reg is None:
            row = [name, "-", "-", "-", "-"]
        else:
            row = [name, _num(reg.get("fine_rmse_m")), f"{reg['registrations_accepted']} / {reg['registrations_tried']}",
                   _num(reg.get("nees_fused_mean")), _pct(reg.get("nees_fused_inside_95"))]
        for s in settings:
            t = by_s.get(s, {})
            row += [_num(t.get("ape_rmse_m")), _num(t.get("rpe_10m_rmse_m")), _num(t.get("rpe_100m_rmse_m"))]
        rows.append(row)
    return _table(header, rows)


def _targets(targets: dict) -> str:
    rows = []
    for method, res in targets.items():
        for label, t in res.items():
            target = t["target"]
            rows.append([method, label, _num(t["value"], ".3f"), str(target), "yes" if t["met"] else "**no**"])
    return _table(["method", "target", "value", "bound", "met"], rows) if rows else "(no learned method)"


def render_markdown(results: dict, plots: bool = True) -> str:
    """The whole report; ``plots=False`` leaves out the links to the plot files."""
    settings = list(results["settings"])
    parts = ["# bevloc evaluation", "",
             f"Data: `{results['data']}`; settings: " + ", ".join(f"{k} (`--gps {v}`)" for k, v in results["settings"].items()) + ".",
             "Recall: the map-aligned crop of {c} x {c} cells (side S_cell) around the ground truth; a cell contains "
             "the ground truth when -S_cell/2 <= gt - centre < S_cell/2 on both axes; queries whose ground truth is in no "
             "candidate cell are `uncovered` (not hits). Classical recall: best masked NCC of the window's coloured BEV "
             "over the offsets inside each cell at the true heading. Fine RMSE: accepted registrations vs the ground "
             "truth interpolated at their stamp ({s}). NEES: with the covariance the fusion uses (matcher's + its sigma "
             "floor), on the axes each registration observes (an axis the matcher marked unobserved is left out and the "
             "1-dof NEES mapped to chi2(2) by quantile); 2 and 95 % inside 5.991 when consistent. Trajectory error: evo "
             "APE RMSE and RPE RMSE per 10 m / 100 m of the smoothed trajectory; `(online)` rows are the causal iSAM2 estimates.".format(
                 c=results["config"]["cells_per_axis"], s=settings[0]), ""]
    for name, w in results["worlds"].items():
        parts += [f"## {name} world ({len(w['trajectories'])} trajectories)", "", "### Coarse recall", "",
                  recall_table(w), "", "### Fine match, covariance consistency and trajectory error", "",
                  error_table(w, settings), ""]
        if results.get("targets", {}).get(name):
            parts += ["### Targets", "", _targets(results["targets"][name]), ""]
    if results.get("heldout_vs_test"):
        parts += ["## Held-out world vs test split", ""]
        for method, d in results["heldout_vs_test"].items():
            parts.append(f"- {method}: " + "; ".join(f"{k} {_num(v, '.3f')}" for k, v in d.items()))
        parts.append("")
    failed = [f"{name}/{f}" for name, w in results["worlds"].items() for f in w.get("failed_runs", [])]
    if failed:
        parts += ["## Failed runs (left out of the tables; rerun to retry)", ""] + [f"- {f}" for f in failed] + [""]
    if results.get("skipped"):
        parts += ["## Not evaluated", ""] + [f"- {s}" for s in results["skipped"]] + [""]
    if plots and results.get("plots"):
        parts += ["## Plots", ""] + [f"- [{p}]({p})" for p in results["plots"]] + [""]
    return "\n".join(parts)
