"""End-to-end speed and memory of ``bevloc localize`` in each mode, with per-stage timings.

Generates a synthetic bag (small preset, 512 x 384 camera, a test drive of ``--frames`` images at
10 Hz; cached in ``--work``; 6000 frames = a 10-minute bag, about 12 minutes to write), then runs
the same loop as the CLI — bag decoding, ``Localizer.step`` (fusion, lifting into the local BEV,
registration) — once per mode, each mode in a fresh process of its own so that its peak memory is
its own, and times each stage. The reference is the camera rate: a real-time factor > 1 means
faster than the 10 Hz the frames were recorded at.

Modes (``--modes``, default all): ``classical``; ``learned`` (the shipped chip model or
``--checkpoint``, torch backend; skipped without torch); ``learned_onnx`` (the same on ONNX Runtime,
``--onnx``); ``dense`` (the shipped dense model or ``--dense``, loaded as ``bevloc localize`` does:
ONNX Runtime for the shipped one or an export folder, torch for a .safetensors file); ``combined``
(``bevloc localize --mode combined`` with the same model as ``dense``).

Prints a table, then as the last line one JSON object: per mode ``fps_<mode>`` and
``realtime_factor_<mode>``, its stage medians in ms (``<mode>_<stage>_ms``), and its memory: the
peak resident set (``peak_rss_mb_<mode>``), its growth per 1000 frames fitted after the warm-up
(``rss_mb_per_1000_frames_<mode>``) with the 10-minute-bag extrapolation, and the drift of the cost
per frame (``step_ms_last_over_first_<mode>``: the mean step time of the last minute of frames over
that of the first minute after the warm-up; tenths of the run for runs under 2 minutes) and of its
part outside the matchers' own stages (``rest_ms_last_over_first_<mode>``: the step less each
registration's render, scan and statistics, whose cost follows the scene and the search window
rather than the length of the drive), and per stage called once a frame (graph, odometry, lifting)
the same ratio (``<mode>_<stage>_last_over_first``).
``peak_rss_mb``, ``rss_mb_per_1000_frames``, ``est_rss_mb_10min_bag`` and
``step_ms_last_over_first_tenth`` unsuffixed are those of the product's default mode (combined;
``memory_mode`` names the mode they come from when it was not run).
``fps_learned`` is the torch learned run (= ``fps_learned_torch``).
With the rerun SDK installed (``bevloc[viz]``) each mode is also run a second time writing a
``--rerun`` recording (``bevloc.localize.recording``, closed inside the timed pass):
``fps_*_rerun``, the overhead in per cent of the frame rate and the recording's size per frame
(``--no-rerun`` skips it).

The bag is read as ``bevloc localize`` reads it (``localize.stream.prefetch_frames_for``: a few
frames ahead in a background thread in the classical mode, in the loop in the others; ``--prefetch
N`` forces N); ``--prefetch-reference`` also runs each mode with the other choice, in the same
process, and prints the ratio of reading ahead to reading in the loop (``prefetch_speedup_<mode>``).

    python benchmarks/bench_localize.py [--frames N] [--modes M ...] [--work DIR] [--threads N] [--checkpoint CKPT] [--onnx DIR] [--dense CKPT] [--prefetch N] [--prefetch-reference] [--no-rerun]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import bevloc
from bevloc.io import BagReader
from bevloc.localize import Localizer, LocalizerConfig
from bevloc.io.prefetch import Prefetch
from bevloc.localize.stream import PREFETCH_FRAMES, RELEASE_EVERY, prefetch_frames_for, release_free_heap
from bevloc.maps import load_map


def _world(work: Path, frames: int) -> Path:
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    out = work / f"bench_localize_test_{frames}"
    if not (out / "splits.json").is_file():
        cfg = preset("small")
        # only the test drive is timed: the train and validation drives get the minimum of 2 images
        cfg = replace(cfg, splits=replace(cfg.splits, frames=2, test_frames=frames), world=replace(cfg.world, size=500.0))
        print(f"generating a {frames}-frame bag in {out} (once)")
        generate(cfg, out, progress=frames >= 1000)
    return out


def _run(bag: Path, m, model, rerun: Path | None = None, mode: str | None = None, prefetch: int = PREFETCH_FRAMES,
         max_frames: int | None = None) -> dict:
    """One pass over the bag with a fresh Localizer; frames/s, stage medians and memory. ``rerun``:
    also record the run there, as ``bevloc localize --rerun`` does (the recorder is closed, i.e. the
    file finished, inside the timed pass)."""
    from bevloc.localize.recording import open_recorder

    loc = Localizer(LocalizerConfig(), m, model, mode=mode)
    recorder = open_recorder(rerun, m, loc.mode)
    decode, step, record, rss, scans = [], [], [], [], []
    t_all = time.perf_counter()
    # as bevloc localize's frame loop reads the bag: ``prefetch`` frames ahead in a thread (0: in the loop)
    it = Prefetch(BagReader(bag).frames(), depth=prefetch) if prefetch > 0 else iter(BagReader(bag).frames())
    n = 0
    while True:
        t0 = time.perf_counter()
        frame = next(it, None) if max_frames is None or n < max_frames else None
        if frame is None:
            if isinstance(it, Prefetch):
                it.close()
            break
        t1 = time.perf_counter()
        r = loc.step(frame)
        t2 = time.perf_counter()
        recorder.frame(frame, r, loc)
        record.append(1e3 * (time.perf_counter() - t2))
        decode.append(1e3 * (t1 - t0))
        step.append(1e3 * (t2 - t1))
        # the matchers' own stages of this step (render, scan, statistics): their cost follows the
        # scene and the search window, the rest of the step is what could grow with the drive
        scans.append(1e3 * sum(sum(reg.diagnostics.seconds.values()) for _, reg, _ in r.registrations))
        n += 1
        if n % RELEASE_EVERY == 0:  # as bevloc localize's frame loop does (localize.stream)
            release_free_heap()
        if n % 25 == 0:
            rss.append((n, _rss_mb()))
    t_close = time.perf_counter()
    recorder.close()
    close_ms = 1e3 * (time.perf_counter() - t_close)
    wall = time.perf_counter() - t_all
    # the growth is fitted after the warm-up (caches, allocator, lazy imports): from a quarter of
    # the run, at least frame 100; the cost per frame compares the last tenth with the first
    # tenth after the same warm-up
    warm = max(100, n // 4)
    tail = [(a, b) for a, b in rss if a >= warm]
    slope = float(np.polyfit([a for a, _ in tail], [b for _, b in tail], 1)[0]) if len(tail) >= 3 else float("nan")
    span = 600 if n - warm >= 1200 else max(1, (n - warm) // 10)  # a minute at 10 Hz, else a tenth
    first_ms = float(np.mean(step[warm:warm + span])) if n > warm else float("nan")
    last_ms = float(np.mean(step[-span:])) if n > warm else float("nan")
    # the stages called once per frame, first minute against last (what grows, if anything)
    per_frame = {k: v for k, v in loc.stage_calls().items() if len(v) == n}
    stage_drift = {k: round(float(np.mean(v[-span:]) / np.mean(v[warm:warm + span])), 3)
                   for k, v in per_frame.items() if n > warm and np.mean(v[warm:warm + span]) > 0}
    rest = np.asarray(step) - np.asarray(scans)
    rest_first = float(np.mean(rest[warm:warm + span])) if n > warm else float("nan")
    rest_last = float(np.mean(rest[-span:])) if n > warm else float("nan")
    return {"fps": n / wall, "frames": n, "decode_ms": float(np.median(decode)), "step_ms": float(np.median(step)),
            "stages": loc.timings(), "registrations": len(loc.graph.registrations),
            "peak_rss_mb": _rss_mb("VmHWM"),
            "rss_mb_per_1000_frames": 1000.0 * slope, "rss_fit_from_frame": warm,
            "step_ms_first": first_ms, "step_ms_last": last_ms, "drift_span_frames": span,
            "rest_ms_first": rest_first, "rest_ms_last": rest_last, "stage_last_over_first": stage_drift, "rrd_mb": rerun.stat().st_size / 1e6 if rerun is not None else None,
            "record_ms_mean": float(np.mean(record)) if record else 0.0, "record_ms_median": float(np.median(record)) if record else 0.0,
            "close_ms": close_ms, "record_share": (sum(record) / 1e3 + close_ms / 1e3) / wall if record else 0.0}


def _rss_mb(field: str = "VmRSS") -> float:
    """This process's resident set (``VmHWM``: its peak) in MB. The peak is read here, not from
    ``getrusage``, whose ``ru_maxrss`` survives ``exec`` and so starts at the parent's peak."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


MODES = ("classical", "learned", "learned_onnx", "dense", "combined")


def _model(mode: str, args):
    """The model a mode runs and its Localizer mode ("skip": it cannot run in this install)."""
    from bevloc.backends import torch_available

    if mode == "classical":
        return None, None
    if mode == "learned":
        if not torch_available():
            return None, "skip"
        import torch

        from bevloc.backends import load_backend

        torch.set_num_threads(args.threads)
        return load_backend(args.checkpoint, "torch"), "learned"
    if mode == "learned_onnx":
        from bevloc.backends.onnx_backend import OnnxBackend
        from bevloc.models import default_onnx

        return OnnxBackend(args.onnx or default_onnx(), threads=args.threads), "learned"
    from bevloc.localize.run import load_dense_model

    if args.dense is not None and str(args.dense).endswith(".safetensors"):
        import torch

        torch.set_num_threads(args.threads)
    return load_dense_model(args.dense), mode


def _one(mode: str, args) -> dict:
    """This process's run of one mode (and its rerun pass): the ``_run`` dicts."""
    bevloc.set_num_threads(args.threads)
    bag = _world(Path(args.work), args.frames) / "test_00.bag"
    model, loc_mode = _model(mode, args)
    if loc_mode == "skip":
        return {"skipped": "torch is not installed"}
    m = load_map(bag.parent / "map.tif")
    pf = prefetch_frames_for(loc_mode or "classical") if args.prefetch is None else args.prefetch
    if args.prefetch_reference:  # two passes to compare: warm up first, so that neither gets the warm-up
        _run(bag, m, model, mode=loc_mode, prefetch=pf, max_frames=30)
    out = {"run": _run(bag, m, model, mode=loc_mode, prefetch=pf) | {"prefetch": pf}}
    if args.prefetch_reference:  # the other choice, in this process: read ahead or in the loop
        other = 0 if pf > 0 else PREFETCH_FRAMES
        out["prefetch_reference"] = _run(bag, m, model, mode=loc_mode, prefetch=other) | {"prefetch": other}
    if not args.no_rerun and importlib.util.find_spec("rerun") is not None:
        with tempfile.TemporaryDirectory() as tmp:
            out["rerun"] = _run(bag, m, model, Path(tmp) / f"{mode}.rrd", mode=loc_mode, prefetch=pf)
    return out


def _child_args(args) -> list[str]:
    out = ["--frames", str(args.frames), "--work", str(args.work), "--threads", str(args.threads)]
    out += (["--prefetch", str(args.prefetch)] if args.prefetch is not None else []) + (["--prefetch-reference"] if args.prefetch_reference else [])
    for k in ("checkpoint", "onnx", "dense"):
        if getattr(args, k) is not None:
            out += [f"--{k}", str(getattr(args, k))]
    return out + (["--no-rerun"] if args.no_rerun else [])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="images in the test drive (6000 = a 10-minute bag)")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="modes to run (default: all)")
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "bevloc-bench"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--checkpoint", default=None, help="model for the torch learned run (default: the shipped one)")
    ap.add_argument("--onnx", default=None, help="ONNX export for the onnx learned run (default: the shipped one)")
    ap.add_argument("--dense", default=None, help="model for the dense and combined runs (default: the shipped dense model)")
    ap.add_argument("--no-rerun", action="store_true", help="skip the passes that write a rerun recording")
    ap.add_argument("--prefetch", type=int, default=None,
                    help=f"frames read ahead in a thread (default: as bevloc localize does, {PREFETCH_FRAMES} in the classical mode "
                         "and 0, read in the loop, in the others)")
    ap.add_argument("--prefetch-reference", action="store_true",
                    help="also run each mode with the other choice (reading ahead or in the loop): prefetch_speedup_<mode>")
    ap.add_argument("--one", default=None, choices=MODES, help=argparse.SUPPRESS)  # internal: one mode, in this process
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(_one(args.one, args)))
        return
    bag = _world(Path(args.work), args.frames) / "test_00.bag"  # generated once, before the timed children
    res, rec, ref = {}, {}, {}
    load = {}
    for mode in args.modes:
        load[mode] = round(os.getloadavg()[0], 2)
        r = subprocess.run([sys.executable, __file__, "--one", mode, *_child_args(args)], capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"bench_localize: the {mode} run failed:\n{r.stderr[-3000:]}")
        got = json.loads(r.stdout.strip().splitlines()[-1])
        if "skipped" in got:
            print(f"-- {mode}: skipped ({got['skipped']})")
            continue
        res[mode] = got["run"]
        if "rerun" in got:
            rec[mode] = got["rerun"]
        if "prefetch_reference" in got:
            ref[mode] = got["prefetch_reference"]
    print(f"{args.frames} frames of {bag} (512 x 384), {args.threads} threads, each mode in its own process; "
          f"load average before each: {load}")
    for mode, r in res.items():
        print(f"-- {mode}: {r['fps']:.1f} frames/s (real-time factor {r['fps'] / 10.0:.2f} at 10 Hz), "
              f"{r['registrations']} registrations, peak RSS {r['peak_rss_mb']:.0f} MB, "
              f"growth {r['rss_mb_per_1000_frames']:.1f} MB per 1000 frames (from frame {r['rss_fit_from_frame']}), "
              f"step {r['step_ms_first']:.1f} -> {r['step_ms_last']:.1f} ms, outside the matchers' stages "
              f"{r['rest_ms_first']:.1f} -> {r['rest_ms_last']:.1f} ms (first / last {r['drift_span_frames']} frames)")
        print("per-frame stages, last minute / first: " + ", ".join(f"{k} {v:.2f}" for k, v in r["stage_last_over_first"].items()))
        print(f"{'stage':<16}{'median ms':>10}")
        print(f"{'decode':<16}{r['decode_ms']:>10.2f}")
        for k, v in r["stages"].items():
            print(f"{k:<16}{v:>10.2f}")
        print(f"{'step (all)':<16}{r['step_ms']:>10.2f}")
        if mode in rec:
            q = rec[mode]
            print(f"-- {mode} + --rerun: {q['fps']:.1f} frames/s ({100.0 * (1.0 - q['fps'] / r['fps']):.1f} % fewer than without), "
                  f"recording {q['record_ms_mean']:.2f} ms per frame (mean; median {q['record_ms_median']:.2f}; "
                  f"{100.0 * q['record_share']:.1f} % of the pass with the closing), "
                  f"closing {q['close_ms']:.0f} ms, file {q['rrd_mb']:.1f} MB ({1e3 * q['rrd_mb'] / q['frames']:.0f} kB/frame)")
    out: dict = {"frames": next((r["frames"] for r in res.values()), 0), "load_average_before": load,
                 **{f"prefetch_{mode}": r["prefetch"] for mode, r in res.items()}}
    for mode, r in res.items():
        growth = r["rss_mb_per_1000_frames"]
        # a 10-minute bag at 10 Hz: the peak of this run plus the measured growth per frame
        mem10 = r["peak_rss_mb"] + (max(0.0, growth) if np.isfinite(growth) else 0.0) * max(0, 6000 - r["frames"]) / 1000.0
        out.update({f"fps_{mode}": round(r["fps"], 2), f"realtime_factor_{mode}": round(r["fps"] / 10.0, 3),
                    f"decode_ms_{mode}": round(r["decode_ms"], 3),
                    **{f"{mode}_{k}_ms": v for k, v in r["stages"].items()},
                    f"peak_rss_mb_{mode}": round(r["peak_rss_mb"], 1),
                    f"rss_mb_per_1000_frames_{mode}": round(growth, 2), f"est_rss_mb_10min_bag_{mode}": round(mem10, 1),
                    f"step_ms_last_over_first_{mode}": round(r["step_ms_last"] / r["step_ms_first"], 3),
                    f"rest_ms_last_over_first_{mode}": round(r["rest_ms_last"] / r["rest_ms_first"], 3),
                    **{f"{mode}_{k}_last_over_first": v for k, v in r["stage_last_over_first"].items()}})
    if "learned" in res:
        out["fps_learned_torch"] = out["fps_learned"]
    default = next((k for k in ("combined", "dense", "classical") if k in res), next(iter(res), None))
    if default is not None:  # the product's default mode (bevloc localize without --mode: combined)
        out.update({"peak_rss_mb": out[f"peak_rss_mb_{default}"], "rss_mb_per_1000_frames": out[f"rss_mb_per_1000_frames_{default}"],
                    "est_rss_mb_10min_bag": out[f"est_rss_mb_10min_bag_{default}"], "rss_fit_from_frame": res[default]["rss_fit_from_frame"],
                    "step_ms_last_over_first_tenth": out[f"step_ms_last_over_first_{default}"], "memory_mode": default})
    for mode, q in ref.items():
        ahead, inloop = (res[mode], q) if res[mode]["prefetch"] > 0 else (q, res[mode])
        print(f"-- {mode}: {ahead['fps']:.1f} frames/s reading the bag {ahead['prefetch']} frames ahead, "
              f"{inloop['fps']:.1f} reading it in the loop: reading ahead is {ahead['fps'] / inloop['fps']:.2f}x")
        out[f"fps_{mode}_prefetch_{q['prefetch']}"] = round(q["fps"], 2)
        out[f"prefetch_speedup_{mode}"] = round(ahead["fps"] / inloop["fps"], 3)
    for mode, q in rec.items():
        out[f"fps_{mode}_rerun"] = round(q["fps"], 2)
        out[f"rerun_overhead_{mode}_pct"] = round(100.0 * (1.0 - q["fps"] / res[mode]["fps"]), 1)
        out[f"rerun_record_ms_mean_{mode}"] = round(q["record_ms_mean"], 3)
        out[f"rerun_record_share_{mode}_pct"] = round(100.0 * q["record_share"], 1)
        out[f"rerun_kb_per_frame_{mode}"] = round(1e3 * q["rrd_mb"] / q["frames"], 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
