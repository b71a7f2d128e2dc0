"""Localize every trajectory of a development set (``tools/synth_dev.py``) with GPS at the start
only, under a localizer config, and print APE RMSE per trajectory and pooled (JSON last line).

This is the loop that localization settings are chosen with; the test trajectories are only
evaluated afterwards, with ``bevloc eval``.

    python tools/dev_localize.py data/dev --out out/dev/base [--preset NAME] [--config FILE] [--classical]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from bevloc.localize.localizer import LocalizerConfig, load_localizer_config
from bevloc.localize.run import localize_bag


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--preset", help="named LocalizerConfig preset (bevloc.config.preset_names())")
    ap.add_argument("--config", type=Path, help="YAML/JSON LocalizerConfig overrides (on top of --preset)")
    ap.add_argument("--checkpoint", help="model (default: the shipped one)")
    ap.add_argument("--classical", action="store_true")
    ap.add_argument("--max-trajectories", type=int)
    ap.add_argument("--only", help="comma-separated trajectory names (default: all)")
    args = ap.parse_args()
    cfg = load_localizer_config(args.config, preset=args.preset) if args.config or args.preset else LocalizerConfig()
    cfg = replace(cfg, fusion=replace(cfg.fusion, gps_mode="first"))
    model = None
    if not args.classical:
        from bevloc.models import default_checkpoint
        from bevloc.models.model import BEVLocModel

        model = BEVLocModel.from_checkpoint(str(args.checkpoint or default_checkpoint()))
    doc = json.loads((args.data / "splits.json").read_text())["world"]
    rows = {}
    names = doc["test"] if not args.only else [n for n in doc["test"] if n in args.only.split(",")]
    for name in names[: args.max_trajectories or None]:
        t = doc["trajectories"][name]
        s = localize_bag(args.data / t["bag"], args.data / doc["map"]["tif"], args.out / name, config=cfg, model=model,
                         gt=args.data / t["gt"], progress=False)
        m = s["metrics_vs_ground_truth"]
        rows[name] = {k: round(m[k]["ape_rmse"], 2) for k in ("odometry", "bevloc", "bevloc_online")}
        rows[name]["fps"] = s["frames_per_second"]
        rows[name]["outcomes"] = s["fusion"]["registration_outcomes"]
        print(name, rows[name], flush=True)

    def pooled(key: str) -> float:
        sq = [rows[n][key] ** 2 * doc["trajectories"][n]["frames"] for n in rows]
        return round(math.sqrt(sum(sq) / sum(doc["trajectories"][n]["frames"] for n in rows)), 2)

    print(json.dumps({"per_trajectory": rows, "pooled": {k: pooled(k) for k in ("odometry", "bevloc", "bevloc_online")}}))


if __name__ == "__main__":
    main()
