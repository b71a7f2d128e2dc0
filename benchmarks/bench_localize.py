"""End-to-end speed of ``bevloc localize`` (classical mode) with per-stage timings.

Generates a synthetic bag (small preset, 512 x 384 camera, ``--frames`` images; cached in
``--work``), then runs the same loop as the CLI — bag decoding, ``Localizer.step`` (fusion, lifting
into the local BEV, registration) — and times each stage. The reference is the camera rate: a
real-time factor > 1 means faster than the 10 Hz the frames were recorded at. Prints a table,
then as the last line one JSON object (``fps_classical``, stage medians in ms, ``realtime_factor``).
The learned mode has no shipped model yet, so ``fps_learned`` is not reported.

    python benchmarks/bench_localize.py [--frames N] [--work DIR] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import bevloc
from bevloc.io import BagReader
from bevloc.localize import Localizer, LocalizerConfig
from bevloc.maps import load_map


def _world(work: Path, frames: int) -> Path:
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    out = work / f"bench_localize_{frames}"
    if not (out / "splits.json").is_file():
        cfg = preset("small")
        cfg = replace(cfg, splits=replace(cfg.splits, frames=frames), world=replace(cfg.world, size=500.0))
        print(f"generating a {frames}-frame bag in {out} (once)")
        generate(cfg, out, progress=False)
    return out


class _Timer:
    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = {}

    def wrap(self, obj, name: str, label: str) -> None:
        fn = getattr(obj, name)

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.samples.setdefault(label, []).append(1e3 * (time.perf_counter() - t0))

        setattr(obj, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "bevloc-bench"))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    bevloc.set_num_threads(args.threads)
    world = _world(Path(args.work), args.frames)
    bag = sorted(world.glob("*.bag"))[0]
    m = load_map(world / "map.tif")
    loc = Localizer(LocalizerConfig(), m)
    timer = _Timer()
    timer.wrap(loc.bev, "add", "lift")
    timer.wrap(loc.bev, "render", "local_bev")
    timer.wrap(loc.matcher, "register", "register")
    timer.wrap(loc.graph, "add_frame", "fusion_add")
    timer.wrap(loc.graph, "add_registration", "fusion_reg")
    decode, step = [], []
    t_all = time.perf_counter()
    it = iter(BagReader(bag).frames())
    n = 0
    while True:
        t0 = time.perf_counter()
        frame = next(it, None)
        if frame is None:
            break
        t1 = time.perf_counter()
        loc.step(frame)
        t2 = time.perf_counter()
        decode.append(1e3 * (t1 - t0))
        step.append(1e3 * (t2 - t1))
        n += 1
    wall = time.perf_counter() - t_all
    fps = n / wall
    med = {k: float(np.median(v)) for k, v in timer.samples.items()}
    print(f"{n} frames of {bag.name} (512 x 384), {args.threads} threads, load average {os.getloadavg()[0]:.1f}")
    print(f"{'stage':<14}{'median ms':>10}{'calls':>8}")
    print(f"{'decode':<14}{np.median(decode):>10.2f}{n:>8}")
    for k, v in timer.samples.items():
        print(f"{k:<14}{np.median(v):>10.2f}{len(v):>8}")
    print(f"{'step (all)':<14}{np.median(step):>10.2f}{n:>8}")
    print(f"classical: {fps:.1f} frames/s; real-time factor {fps / 10.0:.2f} at the 10 Hz camera rate")
    out = {"fps_classical": round(fps, 2), "realtime_factor": round(fps / 10.0, 3), "frames": n,
           "decode_ms": round(float(np.median(decode)), 3), "step_ms": round(float(np.median(step)), 3),
           **{f"{k}_ms": round(v, 3) for k, v in med.items()}}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
