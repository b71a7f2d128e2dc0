"""Side by side: the ``results.json`` of several ``tools/real_dev_localize.py`` runs (one per mode)
over the same development places, as one Markdown table of APE RMSE per trajectory against
odometry, pooled, with each mode's integrity figure (accepted registrations beyond 3 sigma of their
own covariance) and, when a combined run is given, whether it stays within 10 % of the better
single mode on every trajectory.

    python tools/real_dev_table.py out/rd_classical out/rd_learned out/rd_combined [--labels A B C] [--out TABLE.md]

Only trajectories present in every run are compared.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def _pool(values: list[tuple[int, float]]) -> float:
    n = sum(p for p, v in values if math.isfinite(v))
    return math.sqrt(sum(p * v * v for p, v in values if math.isfinite(v)) / n) if n else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="real_dev_localize.py output folders")
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    ap.add_argument("--labels", nargs="+", default=None, help="column names (default: each run's mode)")
    args = ap.parse_args()
    docs = [json.loads((r / "results.json").read_text()) for r in args.runs]
    modes = args.labels or [d["mode"] for d in docs]
    if len(modes) != len(docs) or len(set(modes)) != len(modes):
        raise SystemExit(f"--labels: one distinct label per run expected, got {modes}")
    rows = [{(t["place"], t["trajectory"]): t for t in d["trajectories"]} for d in docs]
    keys = sorted(set.intersection(*(set(r) for r in rows)))
    head = "| trajectory | length m | odometry | " + " | ".join(modes) + " |"
    lines = [head, "|" + "---|" * (3 + len(modes))]
    for k in keys:
        t0 = rows[0][k]
        cells = [f"{r[k]['bevloc']:.2f}" for r in rows]
        lines.append(f"| {k[0]}/{k[1]} | {t0['length_m']:.0f} | {t0['odometry']:.2f} | " + " | ".join(cells) + " |")
    pooled = [_pool([(r[k]["poses"], r[k]["bevloc"]) for k in keys]) for r in rows]
    odo = _pool([(rows[0][k]["poses"], rows[0][k]["odometry"]) for k in keys])
    lines.append(f"| **pooled ({len(keys)})** | {sum(rows[0][k]['length_m'] for k in keys):.0f} | **{odo:.2f}** | "
                 + " | ".join(f"**{p:.2f}**" for p in pooled) + " |")
    worse = [sum(r[k]["bevloc"] > r[k]["odometry"] for k in keys) for r in rows]
    lines.append("| worse than odometry | | | " + " | ".join(str(w) for w in worse) + " |")
    integ = []
    for r in rows:
        acc = sum(r[k].get("accepted", 0) for k in keys)
        beyond = sum(r[k].get("beyond_3_sigma", 0) for k in keys)
        integ.append(f"{100 * beyond / acc:.1f} % of {acc}" if acc else "-")
    lines.append("| accepted beyond 3 sigma | | | " + " | ".join(integ) + " |")
    fps = [sum(r[k]["frames"] for k in keys) / sum(r[k]["frames"] / max(r[k].get("fps", float("nan")), 1e-9) for k in keys) for r in rows]
    lines.append("| frames/s (mean) | | | " + " | ".join(f"{f:.1f}" for f in fps) + " |")
    summary = {"modes": modes, "trajectories": len(keys), "pooled": dict(zip(modes, pooled)), "odometry": odo,
               "worse_than_odometry": dict(zip(modes, worse))}
    kinds = [d["mode"] for d in docs]
    if kinds.count("combined") == 1 and kinds.count("classical") == 1 and kinds.count("learned") == 1:
        ic, il, ib = kinds.index("classical"), kinds.index("learned"), kinds.index("combined")
        over = []
        for k in keys:
            best = min(rows[ic][k]["bevloc"], rows[il][k]["bevloc"])
            if rows[ib][k]["bevloc"] > 1.1 * best:
                over.append(f"{k[0]}/{k[1]} ({rows[ib][k]['bevloc']:.2f} m vs {best:.2f} m)")
        lines.append(f"\ncombined more than 10 % worse than the better single mode on {len(over)} of {len(keys)} trajectories"
                     + (": " + ", ".join(over) if over else ""))
        summary["combined_over_10_percent"] = over
    text = "\n".join(lines)
    print(text)
    print(json.dumps(summary))
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
