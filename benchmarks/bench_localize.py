"""End-to-end speed of ``bevloc localize`` (classical and learned modes) with per-stage timings.

Generates a synthetic bag (small preset, 512 x 384 camera, ``--frames`` images; cached in
``--work``), then runs the same loop as the CLI — bag decoding, ``Localizer.step`` (fusion, lifting
into the local BEV, registration) — and times each stage. The reference is the camera rate: a
real-time factor > 1 means faster than the 10 Hz the frames were recorded at. Prints a table,
then as the last line one JSON object (``fps_classical``, ``fps_learned`` with the shipped model on
the torch backend, the same as ``fps_learned_torch``, and ``fps_learned_onnx`` on the ONNX Runtime
backend (``bevloc.backends``) over the same bag in the same process, and ``fps_dense`` for the dense mode with
the shipped dense model (or ``--dense CKPT``; torch); stage medians in ms, real-time
factors, and the resident memory of the torch learned run: the peak and its growth per 1000 frames,
extrapolated to a 10-minute bag). Without torch installed only the onnx learned run is made. With the
rerun SDK installed (``bevloc[viz]``) each mode is also run a second time writing a ``--rerun``
recording (``bevloc.localize.recording``, closed inside the timed pass): ``fps_*_rerun``, the overhead
in per cent of the frame rate and the recording's size per frame (``--no-rerun`` skips it).

    python benchmarks/bench_localize.py [--frames N] [--work DIR] [--threads N] [--checkpoint CKPT] [--onnx DIR] [--dense CKPT] [--no-rerun]
"""

from __future__ import annotations

import argparse
import importlib.util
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
from bevloc.localize.stream import RELEASE_EVERY, release_free_heap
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


def _run(bag: Path, m, model, rerun: Path | None = None) -> dict:
    """One pass over the bag with a fresh Localizer; frames/s, stage medians and memory. ``rerun``:
    also record the run there, as ``bevloc localize --rerun`` does (the recorder is closed, i.e. the
    file finished, inside the timed pass)."""
    import resource

    from bevloc.localize.recording import open_recorder

    loc = Localizer(LocalizerConfig(), m, model)
    recorder = open_recorder(rerun, m, loc.mode)
    decode, step, record, rss = [], [], [], []
    t_all = time.perf_counter()
    it = iter(BagReader(bag).frames())
    n = 0
    while True:
        t0 = time.perf_counter()
        frame = next(it, None)
        if frame is None:
            break
        t1 = time.perf_counter()
        r = loc.step(frame)
        t2 = time.perf_counter()
        recorder.frame(frame, r, loc)
        record.append(1e3 * (time.perf_counter() - t2))
        decode.append(1e3 * (t1 - t0))
        step.append(1e3 * (t2 - t1))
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
    tenth = max(1, (n - warm) // 10)
    first_ms = float(np.median(step[warm:warm + tenth])) if n > warm else float("nan")
    last_ms = float(np.median(step[-tenth:])) if n > warm else float("nan")
    return {"fps": n / wall, "frames": n, "decode_ms": float(np.median(decode)), "step_ms": float(np.median(step)),
            "stages": loc.timings(), "registrations": len(loc.graph.registrations),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "rss_mb_per_1000_frames": 1000.0 * slope, "rss_fit_from_frame": warm,
            "step_ms_first_tenth": first_ms, "step_ms_last_tenth": last_ms, "rrd_mb": rerun.stat().st_size / 1e6 if rerun is not None else None,
            "record_ms_mean": float(np.mean(record)) if record else 0.0, "record_ms_median": float(np.median(record)) if record else 0.0,
            "close_ms": close_ms, "record_share": (sum(record) / 1e3 + close_ms / 1e3) / wall if record else 0.0}


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "bevloc-bench"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--checkpoint", default=None, help="model for the torch learned run (default: the shipped one)")
    ap.add_argument("--onnx", default=None, help="ONNX export for the onnx learned run (default: the shipped one)")
    ap.add_argument("--dense", default=None, help="model for the dense run (default: the shipped dense model, when there is one)")
    ap.add_argument("--no-rerun", action="store_true", help="skip the passes that write a rerun recording")
    args = ap.parse_args()
    from bevloc.backends import torch_available
    from bevloc.backends.onnx_backend import OnnxBackend
    from bevloc.models import default_onnx

    bevloc.set_num_threads(args.threads)
    world = _world(Path(args.work), args.frames)
    bag = sorted(world.glob("*.bag"))[0]
    m = load_map(world / "map.tif")
    res = {"classical": _run(bag, m, None)}
    models: dict = {"classical": None}
    if torch_available():
        import torch

        from bevloc.backends.torch_backend import TorchBackend
        from bevloc.models import default_checkpoint

        torch.set_num_threads(args.threads)
        models["learned"] = TorchBackend.from_checkpoint(args.checkpoint or default_checkpoint())
        res["learned"] = _run(bag, m, models["learned"])
        from bevloc.models import DEFAULT_DENSE_CHECKPOINT
        from bevloc.models.dense import load_dense

        dense = args.dense or (DEFAULT_DENSE_CHECKPOINT if DEFAULT_DENSE_CHECKPOINT.is_file() else None)
        if dense is not None:
            models["dense"] = load_dense(dense)[0]
            res["dense"] = _run(bag, m, models["dense"])
    models["learned_onnx"] = OnnxBackend(args.onnx or default_onnx(), threads=args.threads)
    res["learned_onnx"] = _run(bag, m, models["learned_onnx"])
    rec: dict = {}
    if not args.no_rerun and importlib.util.find_spec("rerun") is not None:
        with tempfile.TemporaryDirectory() as tmp:
            rec = {mode: _run(bag, m, models[mode], Path(tmp) / f"{mode}.rrd") for mode in res}
    print(f"{args.frames} frames of {bag.name} (512 x 384), {args.threads} threads, load average {os.getloadavg()[0]:.1f}")
    for mode, r in res.items():
        print(f"-- {mode}: {r['fps']:.1f} frames/s (real-time factor {r['fps'] / 10.0:.2f} at 10 Hz), "
              f"{r['registrations']} registrations, peak RSS {r['peak_rss_mb']:.0f} MB")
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
    c, on = res["classical"], res["learned_onnx"]
    lr = res.get("learned", on)  # the memory figures: the torch run when there is one
    # a 10-minute bag at 10 Hz: the peak of this run plus the measured growth per frame
    growth = lr["rss_mb_per_1000_frames"]
    mem10 = lr["peak_rss_mb"] + (max(0.0, growth) if np.isfinite(growth) else 0.0) * max(0, 6000 - lr["frames"]) / 1000.0
    fps_torch = round(res["learned"]["fps"], 2) if "learned" in res else None
    out = {"fps_classical": round(c["fps"], 2), "fps_learned": fps_torch, "fps_learned_torch": fps_torch,
           "fps_learned_onnx": round(on["fps"], 2),
           "realtime_factor_classical": round(c["fps"] / 10.0, 3),
           "realtime_factor_learned": round(fps_torch / 10.0, 3) if fps_torch is not None else None,
           "realtime_factor_learned_onnx": round(on["fps"] / 10.0, 3),
           "frames": c["frames"], "decode_ms": round(c["decode_ms"], 3),
           **{f"classical_{k}_ms": v for k, v in c["stages"].items()},
           **({f"learned_{k}_ms": v for k, v in res["learned"]["stages"].items()} if "learned" in res else {}),
           **{f"learned_onnx_{k}_ms": v for k, v in on["stages"].items()},
           **({"fps_dense": round(res["dense"]["fps"], 2), "realtime_factor_dense": round(res["dense"]["fps"] / 10.0, 3),
               **{f"dense_{k}_ms": v for k, v in res["dense"]["stages"].items()}} if "dense" in res else {}),
           "peak_rss_mb": round(lr["peak_rss_mb"], 1), "rss_mb_per_1000_frames": round(lr["rss_mb_per_1000_frames"], 2),
           "est_rss_mb_10min_bag": round(mem10, 1), "rss_fit_from_frame": lr["rss_fit_from_frame"],
           "step_ms_last_over_first_tenth": round(lr["step_ms_last_tenth"] / lr["step_ms_first_tenth"], 3)}
    for mode, q in rec.items():
        out[f"fps_{mode}_rerun"] = round(q["fps"], 2)
        out[f"rerun_overhead_{mode}_pct"] = round(100.0 * (1.0 - q["fps"] / res[mode]["fps"]), 1)
        out[f"rerun_record_ms_mean_{mode}"] = round(q["record_ms_mean"], 3)
        out[f"rerun_record_share_{mode}_pct"] = round(100.0 * q["record_share"], 1)
        out[f"rerun_kb_per_frame_{mode}"] = round(1e3 * q["rrd_mb"] / q["frames"], 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
