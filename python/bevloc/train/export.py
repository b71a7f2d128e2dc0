"""``bevloc export RUN_DIR --out MODEL.pt``: a training run's weights as an inference checkpoint.

The training checkpoint also holds the optimiser, scheduler and RNG states (about three times the
weights); the exported file holds the configuration, the weights and the calibration of the learned
registration: the softmax temperature chosen on the run's *validation* split
(``bevloc.matching.calibrate``). This is how the shipped default model was made (``configs/small.yaml``).
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a `bevloc train` run folder (checkpoint.pt, config.json)")
    p.add_argument("--out", required=True, metavar="MODEL", help="the inference checkpoint to write (atomically)")
    p.add_argument("--data", metavar="DATA_DIR", default=None,
                   help="the `bevloc synth` folder the run trained on: calibrate the temperature on its validation split")
    p.add_argument("--queries", type=int, default=80, help="validation windows used for the calibration (default 80)")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .._paths import output_file
    from ..errors import ConfigError
    from ..models import BEVLocModel
    from ..models.config import from_dict
    from .run import RunConfig, _samples

    output_file(args.out)
    run_dir = Path(args.run_dir)
    ckpt, cfg_path = run_dir / "checkpoint.pt", run_dir / "config.json"
    if not ckpt.is_file() or not cfg_path.is_file():
        raise ConfigError(f"{run_dir}: not a `bevloc train` run folder (needs checkpoint.pt and config.json)")
    model = BEVLocModel.from_checkpoint(str(ckpt))
    meta: dict = {"trained_steps": None}
    log = run_dir / "validation.jsonl"
    if log.is_file():
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        meta = {"trained_steps": rows[-1].get("step") if rows else None, "validation": rows}
    if args.data is not None:
        from ..matching.calibrate import calibrate_temperature

        cfg = from_dict(RunConfig, json.loads(cfg_path.read_text()), "config")
        res = calibrate_temperature(model, _samples(Path(args.data), "val", cfg), max_queries=args.queries)
        model.calibration = {"temperature": res.temperature, "split": "val", "queries": res.queries, "used": res.used,
                             "inside_95": dict(zip(map(str, res.temperatures), res.inside_95)),
                             "fine_rmse_m": res.fine_rmse_m}
        print(f"temperature {res.temperature} (share inside the 95 % bound "
              f"{res.inside_95[res.temperatures.index(res.temperature)]:.2f} over {res.used} validation registrations)")
    model.save(str(args.out), training=meta)
    size = Path(args.out).stat().st_size / 1e6
    print(f"wrote {args.out} ({size:.1f} MB)")
    return 0
