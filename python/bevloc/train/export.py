"""``bevloc export RUN_DIR --out MODEL.safetensors [--onnx DIR]``: a training run's weights as an
inference checkpoint; ``bevloc export --checkpoint MODEL --onnx DIR``: a model as ONNX.

The training checkpoint also holds the optimiser, scheduler and RNG states (about three times the
weights); the exported file holds the configuration, the weights and the calibration of the learned
registration: the softmax temperature chosen on the run's *validation* split
(``bevloc.train.calibrate``). This is how the shipped default model was made (``configs/small.yaml``).

``--onnx DIR`` also writes the model's four networks as ONNX graphs with a manifest (config and
calibration) to DIR (``bevloc.backends.onnx_export``): what ``bevloc localize --backend onnx`` runs,
without torch. With ``--checkpoint MODEL`` instead of RUN_DIR it exports an existing inference
checkpoint (that is how ``python/bevloc/models/default-small.onnx`` was made).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .._paths import output_file
from ..config import from_dict
from ..errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="?", default=None,
                   help="a `bevloc train` run folder (checkpoint.safetensors, config.json)")
    p.add_argument("--out", metavar="MODEL", default=None, help="with RUN_DIR: the inference checkpoint to write (safetensors, atomically)")
    p.add_argument("--checkpoint", metavar="MODEL", default=None,
                   help="instead of RUN_DIR: an inference checkpoint (safetensors) to export with --onnx")
    p.add_argument("--onnx", metavar="DIR", default=None,
                   help="also write the model as ONNX graphs + manifest.json to DIR (for `bevloc localize --backend onnx`)")
    p.add_argument("--data", metavar="DATA_DIR", nargs="+", default=None,
                   help="the `bevloc synth` folder(s) the run trained on: calibrate the temperature on their validation splits, pooled")
    p.add_argument("--queries", type=int, default=80, help="validation windows used for the calibration (default 80)")


def run(args: argparse.Namespace) -> int:
    # torch: imported to run the command, not to build the ``bevloc`` parser (the base install has no torch)
    from ..models.model import BEVLocModel
    from .calibrate import calibrate_temperature
    from .loop import run_checkpoint
    from .run import RunConfig, load_samples

    if (args.run_dir is None) == (args.checkpoint is None):
        raise ConfigError("export: give either RUN_DIR (with --out) or --checkpoint MODEL (with --onnx)")
    if args.checkpoint is not None:
        if args.onnx is None or args.out is not None or args.data is not None:
            raise ConfigError("export --checkpoint MODEL: needs --onnx DIR (and takes no --out/--data)")
        _write_onnx(BEVLocModel.from_checkpoint(str(args.checkpoint)), args.onnx)
        return 0
    if args.out is None:
        raise ConfigError("export RUN_DIR: --out MODEL is required")
    output_file(args.out)

    run_dir = Path(args.run_dir)
    ckpt, cfg_path = run_checkpoint(run_dir), run_dir / "config.json"
    if not ckpt.is_file() or not cfg_path.is_file():
        raise ConfigError(f"{run_dir}: not a `bevloc train` run folder (needs {ckpt.name} and config.json)")
    model = BEVLocModel.from_checkpoint(str(ckpt))
    meta: dict = {"trained_steps": None}
    log = run_dir / "validation.jsonl"
    if log.is_file():
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        meta = {"trained_steps": rows[-1].get("step") if rows else None, "validation": rows}
    if args.data is not None:
        cfg = from_dict(RunConfig, json.loads(cfg_path.read_text()), "config")
        res = calibrate_temperature(model, load_samples([Path(d) for d in args.data], "val", cfg), max_queries=args.queries)
        model.calibration = {"temperature": res.temperature, "split": "val", "queries": res.queries, "used": res.used,
                             "inside_95": dict(zip(map(str, res.temperatures), res.inside_95)),
                             "fine_rmse_m": res.fine_rmse_m}
        print(f"temperature {res.temperature} (share inside the 95 % bound "
              f"{res.inside_95[res.temperatures.index(res.temperature)]:.2f} over {res.used} validation registrations)")
    model.save(str(args.out), training=meta)
    size = Path(args.out).stat().st_size / 1e6
    print(f"wrote {args.out} ({size:.1f} MB)")
    if args.onnx is not None:
        _write_onnx(model, args.onnx)
    return 0


def _write_onnx(model, out_dir: str) -> None:
    from ..backends.onnx_export import OPSET, export_onnx  # torch (see run)

    folder = export_onnx(model, out_dir)
    size = sum(f.stat().st_size for f in Path(folder).iterdir()) / 1e6
    print(f"wrote {folder} (ONNX opset {OPSET}: ground_image, ground_bev, coarse, fine; {size:.1f} MB)")
