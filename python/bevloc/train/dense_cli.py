"""``bevloc train-dense DATA_DIR [DATA_DIR ...] --out MODEL.safetensors``: train the dense mode's
networks (``bevloc.models.dense``) on the coloured-BEV windows of one or several ``bevloc synth``
folders (``bevloc.train.dense_data``; rendered once into ``--cache``), validating on each folder's
val split; the development places and test trajectories are never read."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", metavar="DATA_DIR", nargs="+", help="`bevloc synth` folders (synthetic and real-orthophoto): train + val splits")
    p.add_argument("--out", required=True, metavar="MODEL", help="the checkpoint to write (.safetensors; the history beside it as .json)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="YAML/JSON overrides of DenseTrainConfig ({steps, batch, lr, net: {dim, width}, ...}); configs/dense.yaml is the shipped model's")
    p.add_argument("--cache", default=None, metavar="DIR", help="where the rendered windows are kept (default: DATA_DIR/.cache/dense)")
    p.add_argument("--steps", type=int, default=None, help="optimizer steps (default 1500)")
    p.add_argument("--batch", type=int, default=None, help="windows per step (default 8)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default 2)")
    p.add_argument("--seed", type=int, default=None)


def run(args: argparse.Namespace) -> int:
    from ..matching.dense import DenseConfig
    from .dense import DenseTrainConfig, train_dense
    from .dense_data import cached_windows

    from ..config import from_dict, merge_overrides, read_overrides, to_dict

    tree = to_dict(DenseTrainConfig())
    if args.config:
        tree = merge_overrides(tree, read_overrides(args.config))
    cfg = from_dict(DenseTrainConfig, tree, "config")
    for k in ("steps", "batch", "threads", "seed"):
        if getattr(args, k) is not None:
            cfg = replace(cfg, **{k: getattr(args, k)})
    grid = DenseConfig()
    crop = grid.grid.shape[0] + 2 * (cfg.search_cells + 6)
    train, val = [], {}
    for d in args.data_dir:
        cache = Path(args.cache) if args.cache else Path(d) / ".cache" / "dense"
        train.append(cached_windows(d, "train", cache, crop=crop, cfg=grid, every=2))
        val[Path(d).name] = cached_windows(d, "val", cache, crop=crop, cfg=grid, every=4)
    print(f"windows: train {[len(w) for w in train]}, val {({k: len(v) for k, v in val.items()})}")
    hist = train_dense(train, val, args.out, cfg)
    best = min(hist["val"], key=lambda r: r["nll"]) if hist["val"] else None
    print(f"checkpoint: {args.out} (best validation at step {best['step'] if best else '-'})")
    return 0
