"""The classical pipeline (Rust kernels) against a plain numpy/OpenCV one (``bevloc.reference``).

Issue #18 asks the classical pipeline to run at least 3x as fast as a plain numpy/OpenCV pipeline
with the same settings, timed in the same run. Both run here on the same frames with the same
``ClassicalConfig`` (the localizer's default) and the same thread count (rayon's pool and
OpenCV's): a synthetic forest drive (small preset, 512 x 384 RGB-D at 10 Hz, generated once into
``--work``) and its aerial map. Per frame, alternating the two implementations so that both see the
same machine load:

* **lift**: one RGB-D frame into the coloured BEV (``LocalBev.add`` / ``ReferenceLocalBev.add``),
  every frame;
* **window**: the last ``window_frames`` BEVs warped by odometry into the newest frame and
  averaged (``render``), at every registration;
* **scan**: aerial target crop, masked NCC volume over (x, y, yaw), softmax statistics and the
  outlier tests (``scan``), at every registration, for two search windows: ``track`` (a confident
  prior: the minimum window, 4 m and +-6 deg, 7 yaws) and ``full`` (a lost one: 16 m and +-20 deg,
  17 yaws). The prior is the ground truth moved by (1.0, -0.7) m and 1.5 deg.

A frame costs ``lift + f (window + scan)`` with ``f`` = registration rate / camera rate (5 / 10 Hz:
the localizer registers every other frame). Prints a table, then as the last line one JSON object:
medians in ms, the ratios reference / classical per stage (``*_vs_reference``) and per frame
(``classical_vs_reference_track``, ``_full``; ``classical_vs_reference`` is the smaller of the
two), and how far the two pipelines' registrations are apart (they compute the same thing).

    python benchmarks/bench_reference.py [--frames N] [--work DIR] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import bevloc
from bevloc.io import BagReader
from bevloc.localize import LocalizerConfig
from bevloc.maps import load_map
from bevloc.matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from bevloc.reference import ReferenceLocalBev, ReferenceMatcher
from bevloc.trajectory import read_tum

PRIOR_OFFSET = np.array([1.0, -0.7])  #: m, added to the ground truth
PRIOR_YAW_OFFSET = math.radians(1.5)


def _world(work: Path, frames: int) -> Path:
    """A small-preset world with one ``frames``-frame drive (bag, ground truth, map), made once."""
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    out = work / f"bench_reference_{frames}"
    if not (out / "splits.json").is_file():
        cfg = preset("small")
        cfg = replace(cfg, splits=replace(cfg.splits, frames=frames, val=0, test=0))
        print(f"generating a {frames}-frame bag in {out} (once)")
        generate(cfg, out, progress=False)
    return out


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t = time.perf_counter()
    out = fn()
    return out, 1e3 * (time.perf_counter() - t)


def run(frames: list, gt: np.ndarray, m: Any, cfg: ClassicalConfig, windows: dict[str, tuple[float, float]]) -> dict:
    """Both pipelines over the frames, alternating per stage; per-call ms and the registrations."""
    impls: dict[str, tuple[Any, Any]] = {"classical": (LocalBev(cfg), ClassicalMatcher(m, cfg)), "reference": (ReferenceLocalBev(cfg), ReferenceMatcher(m, cfg))}
    ms: dict[str, dict[str, list[float]]] = {k: {} for k in impls}
    regs: dict[str, dict[str, list]] = {k: {w: [] for w in windows} for k in impls}
    for n, f in enumerate(frames):
        k = int(np.argmin(np.abs(gt[:, 0] - f.stamp)))
        prior_xy, prior_yaw = gt[k, 1:3] + PRIOR_OFFSET, float(gt[k, 3]) + PRIOR_YAW_OFFSET
        for name, (win, matcher) in impls.items():
            _, t = _timed(lambda: win.add(f, f.odom))
            if n > 0:  # the first call of each stage is the warm-up
                ms[name].setdefault("lift", []).append(t)
            if len(win) < cfg.window_frames:
                continue
            (colour, weight), t = _timed(win.render)
            ms[name].setdefault("window", []).append(t)
            for w, (radius, yaw_range) in windows.items():
                reg, t = _timed(lambda: matcher.scan(f.stamp, colour, weight, prior_xy, prior_yaw, radius, yaw_range))
                ms[name].setdefault(f"scan_{w}", []).append(t)
                regs[name][w].append(reg)
    for name in ms:  # drop each registration stage's first (warm-up) call
        for stage in ("window", *(f"scan_{w}" for w in windows)):
            ms[name][stage] = ms[name][stage][1:]
    return {"ms": {k: {s: statistics.median(v) for s, v in d.items()} for k, d in ms.items()}, "regs": regs,
            "calls": len(ms["classical"]["window"])}


def agreement(regs: dict, windows) -> dict[str, float]:
    """How far the two pipelines' registrations are apart (metres, rad, NCC; share of same verdicts)."""
    dxy, dyaw, dncc, same = [], [], [], []
    for w in windows:
        for a, b in zip(regs["classical"][w], regs["reference"][w]):
            dxy.append(math.hypot(a.x - b.x, a.y - b.y))
            dyaw.append(abs(a.yaw - b.yaw))
            same.append(a.accepted == b.accepted)
            va, vb = a.diagnostics.scan, b.diagnostics.scan
            if va is not None and vb is not None:
                fa, fb = np.isfinite(va.volume), np.isfinite(vb.volume)
                dncc.append(float(np.abs(va.volume[fa] - vb.volume[fa]).max()) if (fa == fb).all() else math.inf)
    return {"max_position_diff_m": max(dxy), "max_yaw_diff_rad": max(dyaw), "max_ncc_diff": max(dncc, default=math.nan),
            "same_verdicts": sum(same) / len(same),
            "accepted": sum(r.accepted for w in windows for r in regs["classical"][w]) / len(same)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames of the drive (the first window_frames - 1 only lift)")
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "bevloc-bench"))
    ap.add_argument("--threads", type=int, default=2, help="rayon and OpenCV threads")
    args = ap.parse_args()
    window = LocalizerConfig().classical.window_frames
    if args.frames < window + 2:
        ap.error(f"--frames: need at least {window + 2} (a full {window}-frame window, then two registrations), got {args.frames}")
    bevloc.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    world = _world(Path(args.work), args.frames)
    bag = sorted(world.glob("*.bag"))[0]
    m: Any = load_map(world / "map.tif")  # an in-memory AerialMap at this size
    gt = read_tum(bag.with_suffix(".gt.tum"))
    frames = list(BagReader(bag).frames())
    lc = LocalizerConfig()
    cfg = lc.classical
    camera_hz = 1.0 / float(np.median(np.diff([f.stamp for f in frames])))
    share = min(1.0, lc.fusion.registration_rate_hz / camera_hz)  # registrations per frame
    probe = ClassicalMatcher(m, cfg)
    windows = {"track": probe.search_window(np.eye(2) * 0.25, math.radians(1.0) ** 2), "full": probe.search_window(None, None)}
    res = run(frames, gt, m, cfg, windows)
    c, r = res["ms"]["classical"], res["ms"]["reference"]
    out: dict[str, Any] = {"frames": len(frames), "registrations": res["calls"], "threads": args.threads,
                           "camera_hz": round(camera_hz, 2), "registration_rate_hz": lc.fusion.registration_rate_hz}
    for stage in c:
        out[f"classical_{stage}_ms"] = round(c[stage], 3)
        out[f"reference_{stage}_ms"] = round(r[stage], 3)
        out[f"{stage}_vs_reference"] = round(r[stage] / c[stage], 3)
    for w in windows:
        frame = {k: d["lift"] + share * (d["window"] + d[f"scan_{w}"]) for k, d in (("classical", c), ("reference", r))}
        out[f"classical_frame_{w}_ms"] = round(frame["classical"], 3)
        out[f"reference_frame_{w}_ms"] = round(frame["reference"], 3)
        out[f"classical_vs_reference_{w}"] = round(frame["reference"] / frame["classical"], 3)
    out["classical_vs_reference"] = min(out[f"classical_vs_reference_{w}"] for w in windows)
    out.update({k: float(f"{v:.3g}") for k, v in agreement(res["regs"], windows).items()})

    print(f"{len(frames)} frames of {bag.name} (512 x 384 at {camera_hz:.0f} Hz), registrations at {lc.fusion.registration_rate_hz:g} Hz "
          f"({res['calls']} timed per window), {args.threads} threads, load average {os.getloadavg()[0]:.1f}")
    print("search windows: " + ", ".join(f"{w} {rad:g} m / +-{a:g} deg" for w, (rad, a) in windows.items()))
    print(f"{'stage (median ms)':<26}{'classical':>10}{'reference':>11}{'ratio':>8}")
    for stage in c:
        print(f"{stage:<26}{c[stage]:>10.2f}{r[stage]:>11.2f}{r[stage] / c[stage]:>7.1f}x")
    for w in windows:
        print(f"{'per frame, ' + w:<26}{out[f'classical_frame_{w}_ms']:>10.2f}{out[f'reference_frame_{w}_ms']:>11.2f}"
              f"{out[f'classical_vs_reference_{w}']:>7.1f}x")
    print(f"agreement: registrations within {out['max_position_diff_m']:.2g} m and {out['max_yaw_diff_rad']:.2g} rad, NCC within "
          f"{out['max_ncc_diff']:.2g}, {100 * out['same_verdicts']:.0f} % same verdicts ({100 * out['accepted']:.0f} % accepted)")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
