"""``bevloc train DATA_DIR [DATA_DIR ...] --out RUN_DIR``: train BEVLoc's three networks on one or
several ``bevloc synth`` folders.

Single process: ``bevloc train world/ --out runs/a --steps 500``; synthetic and real worlds
together: ``bevloc train data/standard data/real --out runs/b``. Several processes (DDP, gloo on
CPU, nccl on CUDA): ``torchrun --nproc_per_node 2 -m bevloc train world/ --out runs/a``.
``--resume`` continues ``RUN_DIR/checkpoint.safetensors`` with ``RUN_DIR/config.json`` exactly.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from .._paths import output_dir
from ..config import from_dict
from ..errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", metavar="DATA_DIR", nargs="+",
                   help="one or several `bevloc synth` folders (synthetic and real-orthophoto worlds; each splits.json names "
                        "train and val trajectories or places): trained as one pool, each folder validated on its own")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder: config.json, log.csv, validation.jsonl, checkpoint.safetensors")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="YAML/JSON overrides: {model: ModelConfig fields, train: TrainConfig fields, sample: SampleConfig "
                        "fields, cells_per_axis, mining, losses, validation}")
    p.add_argument("--preset", choices=("small", "paper"), default="small",
                   help="small: the CPU-trainable shipped model (default); paper: ResNet-101 ground + DINOv2-B aerial")
    p.add_argument("--steps", type=int, default=None, metavar="N", help="optimizer steps in total (TrainConfig.steps)")
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR/checkpoint.safetensors with RUN_DIR/config.json")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: the config's, cpu)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import torch.distributed as dist

    from ..config import read_overrides
    from .run import RunConfig, build_config, train  # torch: only to train, not to build the parser

    output_dir(args.out)  # a file there is a one-line error, before any work
    saved = Path(args.out) / "config.json"
    if args.resume and saved.is_file():
        if args.config is not None:
            raise ConfigError(f"--config: a resumed run keeps its {saved}; drop --config (only --steps/--device may change)")
        cfg = from_dict(RunConfig, json.loads(saved.read_text()), "config")
    else:
        cfg = build_config(args.preset, read_overrides(args.config) if args.config else None)
    tc = cfg.train
    if args.steps is not None:
        tc = replace(tc, steps=args.steps)
    if args.device is not None:
        tc = replace(tc, device=args.device)
    if tc.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"--device: {tc.device} requested but no CUDA device is available")
    cfg = replace(cfg, train=tc)
    rank = 0
    try:
        result = train(args.data_dir, args.out, cfg, resume=args.resume, progress=not args.no_progress)
        rank = dist.get_rank() if dist.is_initialized() else 0
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    losses = ", ".join(f"{k} {v:.4f}" for k, v in result.last_losses.items())
    val = ", ".join(f"{k} {v:.3f}" for k, v in result.last_validation.items())
    if rank == 0:
        print(f"step {result.step} in {result.seconds:.1f} s; losses: {losses}")
        print(f"validation: {val or 'none (no val split)'}; checkpoint: {result.checkpoint}")
    return 0
