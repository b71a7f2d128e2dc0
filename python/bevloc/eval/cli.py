"""``bevloc eval DATA_DIR --out DIR [--checkpoint CKPT ...]``: the paper's metrics, methods side by side."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from .._paths import output_dir
from ..errors import CheckpointError, ConfigError
from ..models import default_checkpoint
from .aggregate import read_targets
from .config import EvalConfig, Method
from .report import error_table, recall_table

__all__ = ["add_arguments", "run", "build_methods"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", metavar="DATA_DIR", help="a `bevloc synth` folder (its splits.json names the test trajectories)")
    p.add_argument("--out", required=True, help="output folder: results.json, results.md, plots/, runs/ (resumable)")
    p.add_argument("--checkpoint", metavar="CKPT", action="append", default=[],
                   help="an extra BEVLoc checkpoint to compare (repeatable); the shipped model is always included when installed")
    p.add_argument("--no-default-model", action="store_true", help="leave out the shipped model")
    p.add_argument("--no-classical", action="store_true", help="leave out the classical RGB registration baseline")
    p.add_argument("--splits", default=None,
                   help="worlds to evaluate, comma-separated: test (the main world's test split), heldout (default: those the folder has)")
    p.add_argument("--max-frames", type=int, help="localize only the first N frames of each bag (smoke runs)")
    p.add_argument("--max-trajectories", type=int, help="only the first N test trajectories of each world")
    p.add_argument("--max-queries", type=int, help="coarse-recall query windows per world (default 200)")
    p.add_argument("--cells-per-axis", type=int, help="recall crop side in cells (default 11, the paper's 378 / 32)")
    p.add_argument("--targets", metavar="FILE", default=None,
                   help="YAML/JSON targets to check on the learned methods ({targets: [{label, metric, op, bound}, ...]}, "
                        "e.g. the repository's tools/eval_targets.yaml); default: none")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_methods(checkpoints: list[str], default_model: bool = True, classical: bool = True) -> tuple[list, list[str]]:
    """(methods, notes on what was left out): classical, the shipped model (``bevloc``), then each
    checkpoint as ``ckpt-<file stem>`` (suffixed on a clash)."""
    methods, notes = [], []
    if classical:
        methods.append(Method("classical"))
    if default_model:
        try:
            methods.append(Method("bevloc", Path(default_checkpoint())))
        except CheckpointError as e:
            notes.append(f"the shipped model (bevloc): {e}")
    names = {m.name for m in methods}
    for c in checkpoints:
        path = Path(c)
        if not path.is_file():
            raise ConfigError(f"--checkpoint: no such file {path}")
        name, i = f"ckpt-{path.stem}", 2
        while name in names:
            name, i = f"ckpt-{path.stem}-{i}", i + 1
        names.add(name)
        methods.append(Method(name, path))
    if not methods:
        raise ConfigError("nothing to evaluate: no classical baseline, no shipped model and no --checkpoint")
    return methods, notes


def run(args: argparse.Namespace) -> int:
    from .pipeline import evaluate  # loads the localizer (GTSAM) and torch: not to build the parser

    output_dir(args.out)

    methods, notes = build_methods(args.checkpoint, not args.no_default_model, not args.no_classical)
    over = {k: v for k, v in {"max_frames": args.max_frames, "max_trajectories": args.max_trajectories,
                              "max_queries": args.max_queries, "cells_per_axis": args.cells_per_axis}.items() if v is not None}
    cfg = dataclasses.replace(EvalConfig(), **over)
    worlds = tuple(s.strip() for s in args.splits.split(",") if s.strip()) if args.splits else None
    targets = read_targets(args.targets) if args.targets else ()
    res = evaluate(args.data, args.out, methods, cfg, worlds, progress=not args.quiet, skipped=notes, targets=targets)
    settings = list(res["settings"])
    for name, w in res["worlds"].items():
        print(f"\n== {name} world: coarse recall (%) ==\n{recall_table(w)}")
        print(f"\n== {name} world: fine match and trajectory error ==\n{error_table(w, settings)}")
    for name, by_method in res.get("targets", {}).items():
        for method, t in by_method.items():
            missed = [k for k, v in t.items() if not v["met"]]
            print(f"targets ({name} world, {method}): {len(t) - len(missed)} of {len(t)} met" + (f"; missed: {', '.join(missed)}" if missed else ""))
    for note in res.get("skipped", []):
        print(f"note: {note}")
    print(f"\nwrote {Path(args.out) / 'results.json'}, {Path(args.out) / 'results.md'} and {len(res['plots'])} plots")
    return 0
