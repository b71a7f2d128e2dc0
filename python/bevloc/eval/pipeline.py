"""``evaluate``: every method on every test trajectory in every setting, then the tables and plots.

Layout of ``out``: ``runs/<world>/<trajectory>/<method>/<setting>/`` (``bevloc localize`` outputs,
reused when complete), ``recall/<world>/<method>.json`` (reused while the checkpoint, trajectories
and recall parameters match), ``cache/`` (decoded frames for the recall queries), ``plots/``,
``results.json`` and ``results.md`` (both atomic). Odometry only is no separate run: it is the
``odometry`` entry of the runs' metrics (the odometry anchored at the run's first estimate).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from .._atomic import write_json_atomic, write_text_atomic
from .._progress import progress as progress_bar
from ..errors import BevlocError
from ..fusion import FusionConfig
from ..models import ModelConfig
from ..trajectory import read_tum
from .aggregate import check_targets, heldout_loss, registration_stats, trajectory_stats
from .config import EvalConfig, Method
from .data import EvalWorld, read_worlds
from .plots import plot_all
from .report import render_markdown
from .runs import ensure_run, read_registrations, run_dir

__all__ = ["evaluate"]


def _recall_entry(rec) -> dict:
    return {"recall": {str(k): v for k, v in rec.recall.items()}, "queries": rec.queries, "uncovered": rec.uncovered}


def _recall_key(m: Method, world: EvalWorld, cfg: EvalConfig) -> dict:
    """What a recall result depends on: reused only when all of it matches."""
    ck = Path(m.checkpoint) if m.checkpoint else None
    return {"method": m.name, "checkpoint": str(ck) if ck else None, "checkpoint_mtime": ck.stat().st_mtime if ck else None,
            "trajectories": [t.name for t in world.trajectories], "k_max": cfg.k_max, "cells_per_axis": cfg.cells_per_axis,
            "max_queries": cfg.max_queries}


def _cached(path: Path, key: dict, compute) -> dict:
    """``compute()``'s result, stored atomically at ``path`` with ``key`` and reused while the key matches."""
    if path.is_file():
        doc = json.loads(path.read_text())
        if doc.get("key") == key:
            return doc["result"]
    result = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, {"key": key, "result": result})
    return result


def _world(world: EvalWorld, methods: list[Method], models: dict, cfg: EvalConfig, out: Path, progress: bool, log) -> dict:
    from .coarse import classical_recall, learned_recall  # coarse needs torch (bevloc.data): only when evaluating

    floor = FusionConfig().registration_sigma_floor_m
    runs: dict = {}
    computed = reused = 0
    bar = progress_bar(world.trajectories, desc=f"eval {world.name}", unit="traj", file=sys.stderr, disable=not progress)
    for traj in bar:
        gt = read_tum(traj.gt)
        per = runs.setdefault(traj.name, {})
        for method in methods:
            for setting, mode in cfg.settings.items():
                bar.set_postfix(method=method.name, setting=setting)
                d = run_dir(out, world.name, traj.name, method.name, setting)
                try:
                    summary, new = ensure_run(d, traj, world.map_tif, method, models.get(method.name), mode, cfg)
                except BevlocError as e:  # one failed run is reported, the others still count
                    log(f"{world.name}/{traj.name}/{method.name}/{setting}: failed: {e}")
                    per.setdefault(method.name, {})[setting] = {"dir": str(d.relative_to(out)), "error": str(e)}
                    continue
                computed, reused = computed + new, reused + (not new)
                regs = read_registrations(d / "trajectory.csv", gt)
                m = summary.get("metrics_vs_ground_truth", {})
                per.setdefault(method.name, {})[setting] = {
                    "dir": str(d.relative_to(out)), "mode": summary.get("mode"), "frames": summary.get("frames"),
                    "metrics": m, "registrations": registration_stats([regs], floor),
                    "_regs": regs,
                }
    bar.close()
    log(f"{world.name}: {computed} runs computed, {reused} reused")
    semi = next(iter(cfg.settings))
    res: dict = {"map": str(world.map_tif), "trajectories": [t.name for t in world.trajectories], "recall": {},
                 "registration": {}, "registration_by_setting": {}, "trajectory": {}}
    learned = [m for m in methods if m.learned]
    for m in learned:
        def compute(m=m) -> dict:
            rec, chip_rmse = learned_recall(models[m.name], world, cfg, out / "cache")
            return {**_recall_entry(rec), "fine_chip_rmse_m": chip_rmse}

        res["recall"][m.name] = _cached(out / "recall" / world.name / f"{m.name}.json", _recall_key(m, world, cfg), compute)
    if any(not m.learned for m in methods):
        model_cfg = models[learned[0].name].cfg if learned else ModelConfig.small()
        key = {**_recall_key(Method("classical"), world, cfg), "cells_of": str(learned[0].checkpoint) if learned else "ModelConfig.small()"}
        res["recall"].update(_cached(out / "recall" / world.name / "classical.json", key, lambda: {
            name: _recall_entry(r) for name, r in classical_recall(world, cfg, out / "cache", model_cfg).items()}))
    def done(name: str, s: str) -> list[dict]:
        return [runs[t][name][s] for t in runs if "error" not in runs[t][name][s]]

    for m in methods:
        by_setting = {s: registration_stats([r["_regs"] for r in done(m.name, s)], floor) for s in cfg.settings}
        res["registration_by_setting"][m.name] = by_setting
        res["registration"][m.name] = by_setting[semi]
        res["trajectory"][m.name] = {s: trajectory_stats([r["metrics"]["bevloc"] for r in done(m.name, s)]) for s in cfg.settings}
        res["trajectory"][m.name + " (online)"] = {
            s: trajectory_stats([r["metrics"]["bevloc_online"] for r in done(m.name, s)]) for s in cfg.settings}
    # odometry only: each trajectory's odometry entry from the first method whose run finished
    res["trajectory"]["odometry"] = {s: trajectory_stats([
        next(per[m.name][s]["metrics"]["odometry"] for m in methods if "error" not in per[m.name][s])
        for per in runs.values() if any("error" not in per[m.name][s] for m in methods)]) for s in cfg.settings}
    res["failed_runs"] = [f"{t}/{name}/{s}: {v['error']}" for t, per in runs.items() for name, by_s in per.items()
                          for s, v in by_s.items() if "error" in v]
    for per in runs.values():
        for by_s in per.values():
            for v in by_s.values():
                v.pop("_regs", None)
    res["runs"] = runs
    res["modes"] = {m.name: sorted({str(v["mode"]) for per in runs.values() for v in per[m.name].values() if "mode" in v})
                    for m in methods}
    return res


def _mode_notes(results: dict) -> list[str]:
    """A learned method whose runs did not run the learned localizer is said so, not hidden."""
    notes = []
    for wname, w in results["worlds"].items():
        for m in results["methods"]:
            modes = w["modes"].get(m["name"], [])
            if m["checkpoint"] and modes and modes != ["learned"]:
                notes.append(f"{m['name']} ({wname} world): `localize_bag` ran in mode {', '.join(modes)} with this checkpoint, so its "
                             "registration and trajectory rows are that mode's numbers; its recall rows are the model's")
    return notes


def evaluate(data_dir: str | Path, out: str | Path, methods: list[Method], cfg: EvalConfig = EvalConfig(),
             worlds: tuple[str, ...] | None = None, progress: bool = True, log=print, skipped: list[str] = (),
             targets: tuple = ()) -> dict:
    """Run the evaluation (module docstring); returns what ``results.json`` holds. ``worlds``:
    ``test`` and/or ``heldout`` (default: those the folder has). ``skipped``:
    notes on methods left out (e.g. the shipped model is not installed), reported as such.
    ``targets``: ``aggregate.Target`` records checked on every learned method (none: no check)."""
    from ..models.model import BEVLocModel  # torch: only when evaluating

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    models = {m.name: BEVLocModel.from_checkpoint(str(m.checkpoint)).eval() for m in methods if m.learned}  # fail fast on a bad file
    found = read_worlds(data_dir, worlds, cfg.max_trajectories)
    results: dict = {
        "data": str(data_dir), "settings": dict(cfg.settings),
        "methods": [{"name": m.name, "checkpoint": str(m.checkpoint) if m.checkpoint else None} for m in methods],
        "config": {"k_max": cfg.k_max, "cells_per_axis": cfg.cells_per_axis, "max_queries": cfg.max_queries,
                   "max_frames": cfg.max_frames, "max_trajectories": cfg.max_trajectories},
        "worlds": {}, "skipped": list(skipped),
    }
    for w in found:
        results["worlds"][w.name] = _world(w, methods, models, cfg, out, progress, log)
    results["skipped"] += _mode_notes(results)
    semi, first = list(cfg.settings)[0], list(cfg.settings)[-1]
    results["targets"] = {name: check_targets(wr, semi, first, targets) for name, wr in results["worlds"].items()} if targets else {}
    if "test" in results["worlds"] and "heldout" in results["worlds"]:
        results["heldout_vs_test"] = heldout_loss(results["worlds"]["test"], results["worlds"]["heldout"], semi, first)
    results["plots"] = [str(p.relative_to(out)) for p in plot_all(results, found, out)]
    write_json_atomic(out / "results.json", _finite(results))
    write_text_atomic(out / "results.md", render_markdown(results))
    return results


def _finite(obj):
    """NaN/inf -> None, so results.json is strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
