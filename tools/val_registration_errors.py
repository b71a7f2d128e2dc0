"""How the learned registration errs on the *validation* split: position error split into along-
and across-track (the robot's forward and left axes at the ground-truth heading), and the yaw
measurement's error, for priors drawn around the ground truth with a given heading error.

This is what the learned registration's error model (``LearnedConfig.covariance_floor_m``,
``along_track_floor_m``) is chosen from; it reads validation windows only.

    python tools/val_registration_errors.py data/standard [--checkpoint CKPT] [--yaw-errors 0,5,10]
        [--config FILE] [--queries 80] [--prior-sigma 2]

Prints one line per heading error and a JSON object last.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from bevloc.config import from_dict, to_dict
from bevloc.localize.localizer import LocalizerConfig, load_localizer_config
from bevloc.matching.learned import LearnedMatcher
from bevloc.models import default_checkpoint
from bevloc.models.model import BEVLocModel
from bevloc.train.run import RunConfig, load_samples
from bevloc.train.samples import collate
from bevloc.train.validate import query_indices
from bevloc.types import wrap_angle


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path, help="a `bevloc synth` folder (its val split is read)")
    ap.add_argument("--checkpoint", help="model (default: the shipped one)")
    ap.add_argument("--config", type=Path, help="LocalizerConfig overrides (its `learned` section is used)")
    ap.add_argument("--yaw-errors", default="0,5,10", help="prior heading errors, degrees (each applied with both signs)")
    ap.add_argument("--queries", type=int, default=80)
    ap.add_argument("--prior-sigma", type=float, default=2.0, help="prior position std-dev around the ground truth, m")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    model = BEVLocModel.from_checkpoint(str(args.checkpoint or default_checkpoint())).eval()
    lcfg = (load_localizer_config(args.config) if args.config else LocalizerConfig()).learned
    run_cfg = from_dict(RunConfig, {**to_dict(RunConfig()), "model": to_dict(model.cfg)}, "config")
    samples = load_samples(args.data, "val", run_cfg)
    matcher = LearnedMatcher(samples.map, model, replace(lcfg, chip_cache=0), temperature=model.calibration.get("temperature"))
    rng = np.random.default_rng(args.seed)
    idx = query_indices(len(samples), args.queries)
    embeddings = []
    for k in idx:
        b = collate([samples[int(k)]])
        n, w = b["images"].shape[:2]
        T = b["T_base_cam"][:, None].expand(n, w, 4, 4)
        embeddings.append((model.ground(b["images"], b["depth"], b["K"], T, b["odom"])[0], b["gt"][0, -1].numpy()))
    out = {}
    for dyaw_deg in [float(v) for v in args.yaw_errors.split(",")]:
        along, cross, yaw_err, nees, reasons = [], [], [], [], {}
        for j, (e_g, gt) in enumerate(embeddings):
            sign = 1.0 if j % 2 == 0 else -1.0
            prior = gt[:2] + rng.normal(0.0, args.prior_sigma, 2)
            prior_yaw = float(gt[2]) + sign * math.radians(dyaw_deg)
            wins, how = matcher.windows(e_g, prior, prior_yaw, args.prior_sigma)
            reg = matcher.assess(0.0, wins, how, 1.0, prior, prior_yaw)
            key = reg.reason.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
            if not reg.accepted:
                continue
            e = np.array([reg.x, reg.y]) - gt[:2]
            c, s = math.cos(gt[2]), math.sin(gt[2])
            along.append(c * e[0] + s * e[1])
            cross.append(-s * e[0] + c * e[1])
            yaw_err.append(math.degrees(float(wrap_angle(reg.yaw - gt[2]))))
            nees.append(float(e @ np.linalg.solve(reg.covariance, e)))
        row = {"accepted": len(along), "queries": len(embeddings), "reasons": reasons,
               "along_rmse_m": round(_rms(np.asarray(along)), 3), "along_mean_m": round(float(np.mean(along)) if along else float("nan"), 3),
               "cross_rmse_m": round(_rms(np.asarray(cross)), 3), "cross_mean_m": round(float(np.mean(cross)) if cross else float("nan"), 3),
               "yaw_rmse_deg": round(_rms(np.asarray(yaw_err)), 2), "nees_median": round(float(np.median(nees)) if nees else float("nan"), 2),
               "nees_inside_95": round(float(np.mean(np.asarray(nees) <= 5.991)) if nees else float("nan"), 3)}
        out[f"{dyaw_deg:g}"] = row
        print(f"yaw error {dyaw_deg:g} deg:", row, flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
