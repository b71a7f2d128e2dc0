"""Coarse recall@k of learned checkpoints, the dense mode's networks and the classical baseline on
the development places of a real-orthophoto set (``bevloc synth --preset real``), per place and
pooled over all queries.

    python tools/real_dev_recall.py data/real --out out/real_recall [--checkpoint CKPT ...] [--dense MODEL ...] [--max-queries 60] [--only METHOD ...]

The metric is ``bevloc eval``'s (``bevloc.eval.coarse``): an 11 x 11-cell crop around the ground
truth, cells of the ground BEV's footprint, hit at k when one of the k best cells contains the
ground truth. The shipped chip model and the shipped dense model (``eval.coarse.dense_recall``: its
best feature dot product inside each cell, on the dense grid) are always included. Writes ``OUT/recall.json`` and
``OUT/recall.md``; resumable per (place, method) through ``OUT/per_place/``. Only dev places are
read; nothing is tuned on them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from bevloc._atomic import write_text_atomic
from bevloc.eval.coarse import classical_recall, dense_recall, learned_recall
from bevloc.eval.config import EvalConfig
from bevloc.eval.data import read_worlds
from bevloc.models import default_checkpoint
from bevloc.models.model import BEVLocModel

KS = (1, 5, 10)


def _entry(rec) -> dict:
    return {"queries": rec.queries, "uncovered": rec.uncovered, "recall": {str(k): rec.recall[k] for k in KS}}


def _pooled(entries: list[dict]) -> dict:
    n = sum(e["queries"] - e["uncovered"] for e in entries)
    rec = {str(k): (sum(e["recall"][str(k)] * (e["queries"] - e["uncovered"]) for e in entries) / n if n else 0.0) for k in KS}
    return {"queries": sum(e["queries"] for e in entries), "uncovered": sum(e["uncovered"] for e in entries), "recall": rec}


def _labelled(items: list[str], default_label) -> dict[str, Path]:
    """``LABEL=PATH`` or ``PATH`` arguments as {label: path}; ``default_label(path)`` names a bare path."""
    out = {}
    for c in items:
        label, _, path = c.rpartition("=")
        out[label or default_label(Path(path))] = Path(path)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--checkpoint", action="append", default=[], help="an extra checkpoint (repeatable): LABEL=PATH or PATH")
    ap.add_argument("--dense", action="append", default=[], help="an extra dense model (repeatable): LABEL=PATH or PATH")
    ap.add_argument("--max-queries", type=int, default=60, help="query windows per place (default 60)")
    ap.add_argument("--places", nargs="*", default=None, help="only these development places")
    ap.add_argument("--only", nargs="*", default=None, metavar="METHOD",
                    help="only these methods: classical, shipped (the chip model), dense (the shipped dense model) or "
                         "an extra one's label ('dense LABEL' for a --dense model); default: all")
    args = ap.parse_args()
    cfg = EvalConfig(max_queries=args.max_queries)
    ckpts = {"shipped": Path(default_checkpoint()), **_labelled(args.checkpoint, lambda p: p.parent.name)}
    models = {k: BEVLocModel.from_checkpoint(p).eval() for k, p in ckpts.items()}
    from bevloc.localize.run import load_dense_model
    from bevloc.models import DEFAULT_DENSE_ONNX

    dense_paths = {"dense": DEFAULT_DENSE_ONNX, **{f"dense {k}": v for k, v in _labelled(args.dense, lambda p: p.stem).items()}}
    dense = {k: load_dense_model(p) for k, p in dense_paths.items()}
    pdocs = {p.parent.name: json.loads(p.read_text()) for p in sorted((args.data / "places").glob("*/splits.json"))}
    dev = sorted(n for n, d in pdocs.items() if d.get("place_split") == "dev" and (not args.places or n in args.places))
    per_dir = args.out / "per_place"
    per_dir.mkdir(parents=True, exist_ok=True)
    table: dict[str, dict[str, dict]] = {}
    for place in dev:
        world = read_worlds(args.data / "places" / place, ("test",))[0]
        for name in [n for n in ("classical", *models, *dense) if args.only is None or n in args.only]:
            f = per_dir / f"{place}.{name.replace(' ', '_')}.json"
            key = {"checkpoint": str(ckpts.get(name, dense_paths.get(name, ""))), "max_queries": cfg.max_queries, "cells": cfg.cells_per_axis}
            done = json.loads(f.read_text()) if f.is_file() else {}
            if done.get("key") == key:
                table.setdefault(name, {})[place] = done["result"]
                continue
            t0 = time.perf_counter()
            if name == "classical":
                res = _entry(classical_recall(world, cfg, args.out / "cache" / place, models["shipped"].cfg)["classical"])
            elif name in dense:
                res = _entry(dense_recall(dense[name], world, cfg, args.out / "cache" / place, models["shipped"].cfg)["dense"])
            else:
                rec, chip = learned_recall(models[name], world, cfg, args.out / "cache" / place)
                res = {**_entry(rec), "fine_chip_rmse_m": chip}
            res["seconds"] = round(time.perf_counter() - t0, 1)
            write_text_atomic(f, json.dumps({"key": key, "result": res}) + "\n")
            table.setdefault(name, {})[place] = res
            print(f"{place} {name}: R@1 {res['recall']['1']:.3f} R@5 {res['recall']['5']:.3f} ({res['seconds']} s)", flush=True)
    pooled = {name: _pooled(list(rows.values())) for name, rows in table.items()}
    write_text_atomic(args.out / "recall.json", json.dumps({"places": dev, "per_place": table, "pooled": pooled,
                                                            "checkpoints": {k: str(v) for k, v in {**ckpts, **dense_paths}.items()}}, indent=2) + "\n")
    names = list(table)
    lines = ["| place | " + " | ".join(f"{n} R@1" for n in names) + " |", "|---" * (len(names) + 1) + "|"]
    for place in dev:
        lines.append(f"| {place} | " + " | ".join(f"{table[n][place]['recall']['1']:.3f}" for n in names) + " |")
    lines.append("| pooled | " + " | ".join(f"{pooled[n]['recall']['1']:.3f}" for n in names) + " |")
    lines.append("| pooled R@5 | " + " | ".join(f"{pooled[n]['recall']['5']:.3f}" for n in names) + " |")
    write_text_atomic(args.out / "recall.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
