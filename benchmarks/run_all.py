"""Run every speed benchmark and ``bevloc eval``, then regenerate BENCHMARKS.md and README's numbers.

Each ``benchmarks/bench_*.py`` prints one JSON object on its last line; ``bevloc eval`` writes
``results.json``. From those alone this script writes ``BENCHMARKS.md`` (the tables, the machine:
CPU model, cores, torch and numpy versions, the date and the exact command) and rewrites the block
between ``<!-- results:start -->`` and ``<!-- results:end -->`` in ``README.md`` with the headline
numbers. No number is typed by hand.

    python benchmarks/run_all.py [DATA_DIR] [--out DIR] [--checkpoint CKPT ...]
    python benchmarks/run_all.py --quick            # smoke: tiny world, few frames, small benchmarks

``DATA_DIR`` defaults to ``data/standard`` (made with ``bevloc synth --preset standard`` when
missing). ``--bench-json FILE`` takes the benchmark lines from a file (``{"bench": name, "result":
{...}}`` per line) instead of running them; ``--eval-results FILE`` an existing results.json. With
``--quick`` the README is only touched when ``--readme`` is given and BENCHMARKS.md goes to OUT.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
START, END = "<!-- results:start -->", "<!-- results:end -->"
#: small arguments per benchmark for --quick
QUICK_ARGS = {
    "bench_fusion": ["--duration", "20"], "bench_geometry": ["--repeats", "2"], "bench_io": ["--frames", "5"],
    "bench_localize": ["--frames", "20"], "bench_maps": ["--repeats", "2", "--batch", "16"], "bench_render": ["--objects", "2000", "--frames", "2", "--ortho", "200"],
    "bench_scan": ["--quick"], "bench_vo": ["--max-frames", "10"], "bench_reference": ["--frames", "14"],
    "bench_large_map": ["--size", "3000", "--frames", "20"],
}


def _bevloc(*args: str) -> list[str]:
    return [sys.executable, "-m", "bevloc", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "python"), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    return env


#: benchmarks that read the evaluation's data folder (given as their first argument)
DATA_BENCHES = ("bench_vo",)


def run_benchmarks(quick: bool, data: Path | None = None) -> list[dict]:
    """Run each bench_*.py; [{"bench", "command", "result"}] from its last stdout line."""
    out = []
    for path in sorted((ROOT / "benchmarks").glob("bench_*.py")):
        cmd = [sys.executable, str(path), *(QUICK_ARGS.get(path.stem, []) if quick else [])]
        if path.stem in DATA_BENCHES:
            if data is None or not (data / "splits.json").is_file():
                continue
            cmd.insert(2, str(data))
        print(f"running {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        before = machine_now()
        p = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=ROOT)
        lines = [ln for ln in p.stdout.strip().splitlines() if ln.strip()]
        entry = {"bench": path.stem, "command": _rel(cmd), "machine": before}
        if p.returncode != 0 or not lines:
            out.append(entry | {"error": (p.stderr.strip().splitlines() or ["no output"])[-1]})
            continue
        try:
            out.append(entry | {"result": json.loads(lines[-1])})
        except json.JSONDecodeError:
            out.append(entry | {"error": f"last line is not JSON: {lines[-1][:80]}"})
    return out


def read_bench_json(path: Path) -> list[dict]:
    """The benchmark lines of a file, their commands' paths as ``_shown`` prints them (a file
    written before may hold absolute ones)."""
    benches = [json.loads(ln) for ln in Path(path).read_text().splitlines() if ln.strip()]
    return [{**b, "command": " ".join(_shown(x) for x in b["command"].split(" "))} if "command" in b else b for b in benches]


def _shown(arg: str) -> str:
    """``arg`` as the reports print it: an absolute path relative to the checkout (no machine's
    folders in BENCHMARKS.md or README), anything else unchanged."""
    return os.path.relpath(arg, ROOT) if os.path.isabs(arg) else arg


def _rel(cmd: list[str]) -> str:
    return " ".join(["python" if c == sys.executable else _shown(c) for c in cmd])


def quick_world(out: Path) -> Path:
    """A tiny world with a test and a held-out split (small preset, 160 x 120, 12 frames)."""
    from dataclasses import replace

    from bevloc.synth import preset
    from bevloc.synth.config import SplitConfig
    from bevloc.synth.pipeline import generate

    if not (out / "splits.json").is_file():
        cfg = preset("small")
        cfg = replace(cfg, camera=replace(cfg.camera, width=160, height=120),
                      splits=SplitConfig(train=1, val=0, test=1, heldout_test=1, frames=12, test_frames=12))
        generate(cfg, out, progress=False)
    return out


def machine_now() -> dict:
    """The CPU model, its current clock (MHz, mean over cores, from /proc/cpuinfo; the nominal
    one where the kernel shows no live clock) and the load average, read just before a benchmark."""
    cpu, mhz = platform.processor() or platform.machine(), []
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
            elif ln.startswith("cpu MHz"):
                mhz.append(float(ln.split(":", 1)[1]))
    except (OSError, ValueError):
        pass
    load = os.getloadavg()
    return {"cpu": cpu, "cpu_mhz": round(sum(mhz) / len(mhz), 1) if mhz else None,
            "load_avg_1m": round(load[0], 2), "load_avg_5m": round(load[1], 2)}


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numpy
    import torch

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": numpy.__version__,
            "torch": torch.__version__, "platform": platform.platform()}


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    return "-" if v is None else str(v)


def render_benchmarks(benches: list[dict], results: dict | None, info: dict, command: str, date: str) -> str:
    sys.path.insert(0, str(ROOT / "python"))
    from bevloc.eval.report import render_markdown

    parts = ["# Benchmarks", "", "Generated by `benchmarks/run_all.py`; every number below comes from that run.", "",
             f"- command: `{command}`", f"- date: {date}", f"- CPU: {info['cpu']} ({info['cores']} cores)",
             f"- Python {info['python']}, numpy {info['numpy']}, torch {info['torch']} ({info['platform']})", "", "## Speed", ""]
    for b in benches:
        parts += [f"### {b['bench']}", "", f"`{b.get('command', '')}`", ""]
        if b.get("machine"):
            mc = b["machine"]
            parts += [f"Before the run: {mc['cpu']}, clock {_fmt(mc['cpu_mhz'])} MHz, load average "
                      f"{_fmt(mc['load_avg_1m'])} (1 min) / {_fmt(mc['load_avg_5m'])} (5 min).", ""]
        if "error" in b:
            parts += [f"failed: {b['error']}", ""]
            continue
        parts += ["| metric | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in b["result"].items()] + [""]
    parts += ["## Accuracy (`bevloc eval`)", ""]
    if results is None:
        parts.append("not run")
    else:
        md = render_markdown(results, plots=False)
        parts.append("\n".join(("#" + ln) if ln.startswith("#") else ln for ln in md.splitlines()[1:]))  # demote headings
    return _strip_root("\n".join(parts) + "\n")


def _strip_root(text: str) -> str:
    """Paths inside the repository relative to its root: no machine paths in tracked files."""
    return text.replace(str(ROOT) + os.sep, "").replace(str(ROOT), ".")


def headline(benches: list[dict], results: dict | None) -> str:
    """The README block: a few numbers from the same results, and a link to BENCHMARKS.md."""
    lines = []
    if results:
        w = results["worlds"].get("test") or next(iter(results["worlds"].values()), None)
        settings = list(results["settings"])
        if w:
            rec, reg, traj = w["recall"], w["registration"], w["trajectory"]
            lines.append(f"`bevloc eval {results['data']}`, {len(w['trajectories'])} test trajectories"
                         + (" (the held-out world's tables are in BENCHMARKS.md)" if "heldout" in results["worlds"] else "") + ":")
            for name, r in rec.items():
                rr = r["recall"]
                lines.append(f"- {name}: coarse recall@1 {_pct(rr.get('1'))} %, recall@10 {_pct(rr.get('10'))} % "
                             f"({r['queries']} queries)")
            odo = traj.get("odometry", {})
            for name, g in reg.items():
                t = traj.get(name, {})
                lines.append(f"- {name}: fine RMSE {_fmt(g.get('fine_rmse_m'))} m ({g['registrations_accepted']} / "
                             f"{g['registrations_tried']} registrations accepted), NEES mean {_fmt(g.get('nees_fused_mean'))}; APE "
                             + ", ".join(f"{s} {_fmt(t.get(s, {}).get('ape_rmse_m'))} m" for s in settings))
            lines.append("- odometry only: APE " + ", ".join(f"{s} {_fmt(odo.get(s, {}).get('ape_rmse_m'))} m" for s in settings))
    for b in benches:
        if b["bench"] == "bench_localize" and "result" in b and "fps_classical" in b["result"]:
            r = b["result"]
            lines.append(f"- `bevloc localize`: {_fmt(r.get('fps_combined'))} frames/s combined (the default), "
                         f"{_fmt(r['fps_classical'])} classical, {_fmt(r.get('fps_dense'))} dense, "
                         f"{_fmt(r.get('fps_learned'))} learned (the shipped chip model; "
                         f"{_fmt(r.get('fps_learned_onnx'))} on the onnx backend); peak RSS "
                         f"{_fmt(r.get('peak_rss_mb'))} MB in the combined mode over {r.get('frames')} frames")
        if b["bench"] == "bench_reference" and "result" in b and "classical_vs_reference" in b["result"]:
            r = b["result"]
            lines.append(f"- classical pipeline vs the same in plain numpy/OpenCV (`bevloc.reference`): "
                         f"{_fmt(r['classical_vs_reference_track'])}x per frame tracking, {_fmt(r['classical_vs_reference_full'])}x "
                         f"with the full search window ({_fmt(r['classical_frame_track_ms'])} / {_fmt(r['classical_frame_full_ms'])} ms per frame)")
        if b["bench"] == "bench_vo" and "result" in b:
            r = b["result"]
            lines.append(f"- built-in RGB-D visual odometry: APE {_fmt(r.get('vo_ape_rmse_mean'))} m, end error "
                         f"{_fmt(r.get('vo_end_error_pct_mean'))} % of the distance (bag odometry: {_fmt(r.get('odom_ape_rmse_mean'))} m)")
    model = shipped_model_line()
    if model:
        lines.append(model)
    lines.append("- all tables, the machine and the command: [BENCHMARKS.md](BENCHMARKS.md)")
    return _strip_root("\n".join(lines))


def shipped_model_line() -> str | None:
    """The shipped model's training record (steps, validation recall before/after, temperature)."""
    path = ROOT / "python" / "bevloc" / "models" / "default-small.safetensors"
    if not path.is_file():
        return None
    from bevloc.models.checkpoint import read_checkpoint_meta

    _, payload = read_checkpoint_meta(path)  # the JSON header only, no tensors, no pickle
    rows = (payload.get("training") or {}).get("validation") or []
    cal = payload.get("calibration") or {}
    if len(rows) < 2:
        return None
    a, b = rows[0], rows[-1]
    rec = lambda r: "/".join(_pct(r.get(f"recall@{k}")) for k in (1, 5, 10))  # noqa: E731
    return (f"- the shipped model (`configs/small.yaml`, {b.get('step')} steps): validation recall@1/5/10 {rec(b)} % over the 5 x 5 cells of the training crop "
            f"(untrained {rec(a)} %), fine error {_fmt(b.get('fine_rmse_m'))} m; temperature {_fmt(cal.get('temperature'))} "
            "calibrated on the validation split")


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def replace_block(text: str, block: str) -> str:
    if START not in text or END not in text or text.index(START) > text.index(END):
        raise SystemExit(f"README: the markers {START} ... {END} are missing")
    a, b = text.index(START) + len(START), text.index(END)
    return text[:a] + "\n" + block + "\n" + text[b:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default=None, help="a `bevloc synth` folder (default data/standard; --quick: a tiny world in OUT)")
    ap.add_argument("--out", default=None, help="evaluation folder (default out/eval; --quick: out/eval-quick)")
    ap.add_argument("--checkpoint", action="append", default=[], help="extra checkpoint for `bevloc eval` (repeatable)")
    ap.add_argument("--quick", action="store_true", help="smoke run: tiny world, few frames, small benchmark arguments")
    ap.add_argument("--bench-json", help="benchmark lines from this file instead of running the benchmarks")
    ap.add_argument("--eval-results", help="use this results.json instead of running `bevloc eval`")
    ap.add_argument("--readme", default=None, help="README to update (default README.md; --quick: none)")
    ap.add_argument("--benchmarks-md", default=None, help="where to write BENCHMARKS.md (default the repo's; --quick: OUT/BENCHMARKS.md)")
    a = ap.parse_args(argv)
    command = "python benchmarks/run_all.py" + ("".join(f" {shlex.quote(_shown(x))}" for x in (argv if argv is not None else sys.argv[1:])))
    out = Path(a.out or (ROOT / "out" / ("eval-quick" if a.quick else "eval")))
    needs_data = not (a.eval_results and a.bench_json)
    data = Path(a.data) if a.data else None
    if data is None and needs_data:
        data = quick_world(out / "world") if a.quick else ROOT / "data" / "standard"
    if data is not None and not a.eval_results and not (data / "splits.json").is_file():
        subprocess.run(_bevloc("synth", str(data), "--preset", "standard"), check=True, env=_env(), cwd=ROOT)
    sys.path.insert(0, str(ROOT / "python"))
    from bevloc._atomic import write_bytes_atomic

    if a.bench_json:
        benches = read_bench_json(Path(a.bench_json))
    else:
        benches = run_benchmarks(a.quick, data)
        # kept before the evaluation runs: ``--bench-json OUT/benchmarks.jsonl`` renders them again
        out.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(out / "benchmarks.jsonl", "".join(json.dumps(b) + "\n" for b in benches).encode())
    if a.eval_results:
        results = json.loads(Path(a.eval_results).read_text())
    else:
        cmd = _bevloc("eval", str(data), "--out", str(out), "--targets", str(ROOT / "tools" / "eval_targets.yaml"), *sum((["--checkpoint", c] for c in a.checkpoint), []))
        if a.quick:
            cmd += ["--max-frames", "12", "--max-queries", "2", "--quiet"]
        subprocess.run(cmd, check=True, env=_env(), cwd=ROOT)
        results = json.loads((out / "results.json").read_text())
    results = {**results, "data": _shown(str(results["data"]))}
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    bm = Path(a.benchmarks_md) if a.benchmarks_md else (out / "BENCHMARKS.md" if a.quick else ROOT / "BENCHMARKS.md")
    write_bytes_atomic(bm, render_benchmarks(benches, results, machine(), command, date).encode())
    readme = Path(a.readme) if a.readme else (None if a.quick else ROOT / "README.md")
    if readme is not None:
        write_bytes_atomic(readme, replace_block(readme.read_text(), headline(benches, results)).encode())
    print(f"wrote {bm}" + (f" and the results block of {readme}" if readme else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
