"""Where the memory of a long ``bevloc localize`` run goes: RSS (and optionally tracemalloc) every N frames.

Runs the CLI's frame loop (``bevloc.localize.stream.stream_frames``, with the real
``TrajectoryWriter`` into ``--out``) over a bag and samples, every ``--every`` frames, the resident
memory and the sizes of the stores that grow with the run: the fusion graph (its factors and
keyframes), the registration records, the loop's own lists (online estimates, odometry poses, GPS
fixes) and the localizer's stage timings. With ``--tracemalloc`` it also takes a tracemalloc
snapshot at each sample and prints the allocation sites that grew most between the first sample
after warm-up and the last (Python and numpy allocations only: gtsam's and the Rust core's heap do
not show there, the difference to the RSS growth is theirs); ``--malloc-trim`` hands freed heap
back to the OS before each sample, so that what still grows is live memory. ``--graph-only N`` instead replays N
frames of synthetic odometry with a registration factor every other frame through a bare
``FusionGraph`` (and ``estimate()`` per frame, as the localizer does), to measure the graph's own
growth. Prints one JSON object: the samples and the growth in MB per 1000 frames (least squares
over the samples after ``--warmup`` frames).

    python tools/memory_profile.py BAG --map MAP --out DIR [--classical] [--every 100] [--tracemalloc]
    python tools/memory_profile.py --graph-only 2000
"""

from __future__ import annotations

import argparse
import ctypes
import json
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np


def rss_mb(kind: str = "VmRSS") -> float:
    """The resident set size of this process, MB (Linux /proc): ``VmRSS`` all of it, ``RssAnon``
    the heap (malloc, numpy, gtsam, Rust), ``RssFile`` mapped files (shared libraries, a mapped bag)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(kind + ":"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _rss() -> dict:
    return {"rss_mb": round(rss_mb(), 1), "rss_anon_mb": round(rss_mb("RssAnon"), 1), "rss_file_mb": round(rss_mb("RssFile"), 1)}


def slope_per_1000(samples: list[dict], key: str, warmup: int) -> float | None:
    """Least-squares growth of ``key`` per 1000 frames over the samples at frame >= ``warmup``."""
    pts = [(s["frame"], s[key]) for s in samples if s["frame"] >= warmup and s.get(key) is not None]
    if len(pts) < 2:
        return None
    x, y = np.array(pts, dtype=np.float64).T
    return round(1000.0 * float(np.polyfit(x, y, 1)[0]), 3)


def _top_growth(first: tracemalloc.Snapshot, last: tracemalloc.Snapshot, frames: int, n: int = 12) -> list[dict]:
    stats = last.compare_to(first, "lineno")
    out = []
    for st in stats[:n]:
        fr = st.traceback[0]
        out.append({"site": f"{fr.filename.split('/python/')[-1]}:{fr.lineno}", "mb": round(st.size_diff / 2**20, 3),
                    "mb_per_1000_frames": round(st.size_diff / 2**20 * 1000.0 / max(frames, 1), 3),
                    "blocks": st.count_diff})
    return out


def profile_bag(args) -> dict:
    from bevloc.backends import load_backend
    from bevloc.io import BagReader
    from bevloc.localize import Localizer, LocalizerConfig
    from bevloc.localize.outputs import TrajectoryWriter
    from bevloc.localize.recording import NullRecorder
    from bevloc.localize.stream import loop_stages_ms, stream_frames
    from bevloc.maps import load_map

    m = load_map(args.map)
    model = None if args.classical else load_backend(args.checkpoint, args.backend)
    loc = Localizer(LocalizerConfig(), m, model)
    out = Path(args.out)
    (out / "volumes").mkdir(parents=True, exist_ok=True)
    writer = TrajectoryWriter(out, m.to_crs(None))
    reader = BagReader(args.bag)
    samples: list[dict] = []
    snaps: list[tuple[int, tracemalloc.Snapshot]] = []
    holder: dict = {}
    t0 = time.perf_counter()

    def sample(n: int) -> None:
        if args.malloc_trim:
            ctypes.CDLL("libc.so.6").malloc_trim(0)
        g = loc.graph
        res = holder.get("res")
        s = {"frame": n, "seconds": round(time.perf_counter() - t0, 2), **_rss(),
             "keyframes": len(g), "factors": g._all_factors.size(), "registrations": len(g.registrations),
             "timing_samples": sum(len(v) for v in loc._times.values())}
        if tracemalloc.is_tracing():
            s["traced_mb"] = round(tracemalloc.get_traced_memory()[0] / 2**20, 2)
            if n >= args.warmup:
                snaps.append((n, tracemalloc.take_snapshot()))
        if res is not None:
            s["est_rows"] = len(res.est_rows)
        samples.append(s)
        print(json.dumps(s), file=sys.stderr)

    def frames():
        n = 0
        for f in reader.frames():
            if n % args.every == 0:
                sample(n)
            yield f
            n += 1
        sample(n)

    if args.tracemalloc:
        tracemalloc.start(1)
    res = stream_frames(frames(), loc, m, writer, NullRecorder(), out, args.max_frames, volumes=0, progress=False)
    holder["res"] = res
    t_smooth = time.perf_counter()
    rss_before = rss_mb()
    loc.smooth()
    result = {"mode": loc.mode, "frames": res.frames, "seconds": round(res.seconds, 2),
              "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
              "stage_ms_per_frame": loop_stages_ms(res, loc),
              "smooth_s": round(time.perf_counter() - t_smooth, 2), "smooth_rss_mb": round(rss_mb() - rss_before, 1),
              "rss_mb_per_1000_frames": slope_per_1000(samples, "rss_mb", args.warmup),
              "rss_anon_mb_per_1000_frames": slope_per_1000(samples, "rss_anon_mb", args.warmup),
              "rss_file_mb_per_1000_frames": slope_per_1000(samples, "rss_file_mb", args.warmup),
              "traced_mb_per_1000_frames": slope_per_1000(samples, "traced_mb", args.warmup),
              "factors_per_1000_frames": slope_per_1000(samples, "factors", args.warmup),
              "samples": samples}
    if len(snaps) >= 2:
        (n0, a), (n1, b) = snaps[0], snaps[-1]
        result["tracemalloc_top_growth"] = _top_growth(a, b, n1 - n0)
    return result


def profile_graph(frames: int, every: int, warmup: int) -> dict:
    """The bare fusion graph: synthetic odometry (a slow left curve, 0.1 s apart), a registration
    near the truth every other frame, ``estimate()`` every frame."""
    from bevloc.fusion import FusionConfig
    from bevloc.fusion.graph import FusionGraph
    from bevloc.types import Registration

    g = FusionGraph(FusionConfig(initial_position=(0.0, 0.0), initial_yaw=0.0))
    samples = []
    t0 = time.perf_counter()
    x = y = yaw = 0.0
    for k in range(frames + 1):
        if k % every == 0:
            samples.append({"frame": k, "seconds": round(time.perf_counter() - t0, 2), **_rss(),
                            "factors": g._all_factors.size()})
        if k == frames:
            break
        stamp = 0.1 * k
        yaw += 0.002
        x += 0.1 * np.cos(yaw)
        y += 0.1 * np.sin(yaw)
        g.add_frame(stamp, np.array([x, y, yaw]))
        if k % 2 == 1 and g.registration_due(stamp):
            g.add_registration(Registration(stamp, x + 0.3, y - 0.2, yaw, np.eye(2) * 0.5, 1e-3, 1.0, True))
        g.estimate()
    return {"mode": "graph_only", "frames": frames, "factors_per_1000_frames": slope_per_1000(samples, "factors", warmup),
            "rss_mb_per_1000_frames": slope_per_1000(samples, "rss_mb", warmup),
            "rss_anon_mb_per_1000_frames": slope_per_1000(samples, "rss_anon_mb", warmup), "samples": samples}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", nargs="?")
    ap.add_argument("--map")
    ap.add_argument("--out", default="/tmp/bevloc-memory")
    ap.add_argument("--classical", action="store_true")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--every", type=int, default=100, help="frames between two samples")
    ap.add_argument("--warmup", type=int, default=200, help="frames left out of the growth fit")
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--tracemalloc", action="store_true", help="also take tracemalloc snapshots (slower)")
    ap.add_argument("--malloc-trim", action="store_true",
                    help="return freed heap to the OS (glibc malloc_trim) before each sample: what then still "
                         "grows is live memory, not fragmentation")
    ap.add_argument("--graph-only", type=int, default=None, metavar="FRAMES")
    args = ap.parse_args()
    if args.graph_only is not None:
        res = profile_graph(args.graph_only, args.every, args.warmup)
    else:
        if args.bag is None or args.map is None:
            ap.error("BAG and --map are required (or --graph-only)")
        res = profile_bag(args)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
