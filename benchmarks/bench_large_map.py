"""Localizing in a map larger than memory: peak RSS and registration time against a small map.

Builds (once, in ``--work``) a synthetic world with one bag, then a tiled GeoTIFF of at least
``--size`` x ``--size`` pixels (default 40000 x 40000 at the world's 0.3 m: 12 km square, 4.8 GB
of RGB, uncompressed by default) written in blocks of rows, with the world's own map at its true place inside and copies
of it around. The same bag is then localized twice, each run in a fresh interpreter so that its
peak resident memory is its own: once in the small map, once in the large one (which
``bevloc.maps.load_map`` keeps on disk as a ``RasterMap``). The reference is the small-map run of
the same invocation. Prints a table, then as the last line one JSON object with the peak RSS of
each run, their difference (target: within 200 MB) and the ratio of the per-frame registration
times (target: within 20 %).

    python benchmarks/bench_large_map.py [--size PX] [--frames N] [--work DIR] [--mode classical|learned] [--compress C] [--keep]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _world(work: Path, frames: int) -> Path:
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    out = work / f"large_map_world_{frames}"
    if not (out / "splits.json").is_file():
        cfg = preset("small")
        cfg = replace(cfg, splits=replace(cfg.splits, frames=frames), world=replace(cfg.world, size=400.0))
        print(f"generating a {frames}-frame bag in {out} (once)", flush=True)
        generate(cfg, out, progress=False)
    return out


def build_large_map(small_tif: Path, out: Path, size: int, rows_per_write: int = 512, compress: str = "none") -> Path:
    """A ``size`` x ``size`` px tiled GeoTIFF (BigTIFF, 512 px tiles; uncompressed by default:
    deflate triples the build time on 2 cores) at the small map's resolution and CRS with the small
    map at its true position (near the middle) and copies of it elsewhere."""
    import rasterio
    from rasterio.transform import Affine
    from rasterio.windows import Window

    if out.is_file():
        with rasterio.open(out) as ds:
            if ds.width >= size and ds.height >= size:
                return out
    with rasterio.open(small_tif) as s:
        img = np.moveaxis(s.read([1, 2, 3]), 0, -1)
        t, crs = s.transform, s.crs
    h, w = img.shape[:2]
    # the small map's pixel (0, 0) lands at (row0, col0) of the large one, a whole tile-copy offset
    col0 = (size // 2 // w) * w
    row0 = (size // 2 // h) * h
    big_t = Affine(t.a, 0.0, t.c - col0 * t.a, 0.0, t.e, t.f - row0 * t.e)
    prof = {"driver": "GTiff", "width": size, "height": size, "count": 3, "dtype": "uint8", "crs": crs,
            "transform": big_t, "tiled": True, "blockxsize": 512, "blockysize": 512, "compress": compress,
            "photometric": "RGB", "BIGTIFF": "YES", "interleave": "pixel"}
    tmp = out.with_name(out.name + ".part")
    cols = np.arange(size) % w
    t0 = time.time()
    with rasterio.open(tmp, "w", **prof) as ds:
        for r in range(0, size, rows_per_write):
            n = min(rows_per_write, size - r)
            rows = np.arange(r, r + n) % h
            block = np.moveaxis(img[rows][:, cols], -1, 0)  # (3, n, size): the small map repeated, aligned with it
            ds.write(np.ascontiguousarray(block), window=Window(0, r, size, n))
            if r // rows_per_write % 8 == 0:
                print(f"  large map: rows {r + n} / {size} ({time.time() - t0:.0f} s)", flush=True)
    os.replace(tmp, out)
    return out


def _child(args: argparse.Namespace) -> None:
    """One localization run; prints its own JSON (peak RSS of this process)."""
    import resource

    from bevloc.localize import LocalizerConfig
    from bevloc.localize.run import localize_bag
    from bevloc.maps import load_map

    model = None
    if args.mode == "learned":
        from bevloc.models import default_checkpoint
        from bevloc.models.model import BEVLocModel

        model = BEVLocModel.from_checkpoint(str(default_checkpoint()))
    m = load_map(args.child_map)
    kind = type(m).__name__
    del m
    t = time.time()
    s = localize_bag(args.child_bag, args.child_map, args.child_out, LocalizerConfig(), model=model, gt=args.child_gt,
                     volumes=0, progress=False)
    print(json.dumps({"map_class": kind, "seconds": time.time() - t, "frames": s["frames"],
                      "timings_ms": s["timings_ms"], "ape": s["metrics_vs_ground_truth"]["bevloc"]["ape_rmse"],
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))


def _run_child(bag: Path, map_path: Path, out: Path, gt: Path, mode: str) -> dict:
    cmd = [sys.executable, __file__, "--child-map", str(map_path), "--child-bag", str(bag), "--child-out", str(out),
           "--child-gt", str(gt), "--mode", mode]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise SystemExit(f"child run failed ({map_path}):\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=40000, help="pixels per side of the large map (default 40000)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--mode", choices=("classical", "learned"), default="classical")
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "bevloc-bench"))
    ap.add_argument("--compress", default="none", help="GeoTIFF compression of the large map (none, deflate, lzw, ...)")
    ap.add_argument("--keep", action="store_true", help="keep the large GeoTIFF for the next run (it is large)")
    for k in ("map", "bag", "out", "gt"):
        ap.add_argument(f"--child-{k}", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_map:
        _child(args)
        return
    work = Path(args.work)
    world = _world(work, args.frames)
    bag = sorted(world.glob("*.bag"))[0]
    gt = Path(str(bag)[:-4] + ".gt.tum")
    t0 = time.time()
    large = build_large_map(world / "map.tif", work / f"large_map_{args.size}.tif", args.size, compress=args.compress)
    build_s = time.time() - t0
    disk_gb = large.stat().st_size / 1e9
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        small = _run_child(bag, world / "map.tif", Path(tmp) / "small", gt, args.mode)
        big = _run_child(bag, large, Path(tmp) / "large", gt, args.mode)
    if not args.keep:
        large.unlink()
    print(f"{small['frames']} frames, {args.mode} mode; large map {args.size} x {args.size} px "
          f"({disk_gb:.2f} GB on disk, built in {build_s:.0f} s), load average {os.getloadavg()[0]:.1f}")
    print(f"{'map':<8}{'class':<12}{'peak RSS MB':>12}{'register ms':>13}{'step s':>8}{'APE m':>8}")
    for name, r in (("small", small), ("large", big)):
        print(f"{name:<8}{r['map_class']:<12}{r['peak_rss_mb']:>12.0f}{r['timings_ms'].get('register', float('nan')):>13.2f}"
              f"{r['seconds']:>8.1f}{r['ape']:>8.3f}")
    reg_ratio = big["timings_ms"]["register"] / small["timings_ms"]["register"]
    print(json.dumps({"size_px": args.size, "mode": args.mode, "frames": small["frames"], "disk_gb": round(disk_gb, 2),
                      "large_map_class": big["map_class"], "peak_rss_mb_small": round(small["peak_rss_mb"], 1),
                      "peak_rss_mb_large": round(big["peak_rss_mb"], 1),
                      "peak_rss_diff_mb": round(big["peak_rss_mb"] - small["peak_rss_mb"], 1),
                      "register_ms_small": small["timings_ms"]["register"], "register_ms_large": big["timings_ms"]["register"],
                      "register_time_ratio": round(reg_ratio, 3), "ape_small": small["ape"], "ape_large": big["ape"]}))


if __name__ == "__main__":
    main()
