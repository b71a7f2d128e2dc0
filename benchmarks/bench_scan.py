"""Dense masked-NCC scan: Rust (``bevloc._core.dense_scan``) vs torch CPU ``conv2d`` and torch
FFT computing the same volume, on the paper's sizes, with the same thread count.

The torch variants get the rotated templates precomputed (their rotation is not timed, which
favours torch); the Rust time includes its own rotation. Every torch volume is checked against
the Rust one. Prints a table, then as the last line a JSON object with the medians (ms) and
``speedup_vs_best_torch`` (the smallest ratio over the cases; per-case ratios in ``cases``).

    python benchmarks/bench_scan.py [--threads 2] [--repeats 5] [--quick]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as tf

from bevloc import _core
# the test oracles live in the repository's tests/reference/, outside the package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference.scan import FLAT_REL, OVERLAP_TOL, centre_features, rotate_template  # noqa: E402

# (name, channels, template side, target side, yaws in degrees)
CASES = [
    ("rgb S32 T64 9 yaws", 3, 32, 64, np.linspace(-20, 20, 9)),
    ("rgb S64 T160 9 yaws", 3, 64, 160, np.linspace(-20, 20, 9)),
    ("feat16 S64 T160 9 yaws", 16, 64, 160, np.linspace(-20, 20, 9)),
    ("feat64 S32 T96 9 yaws", 64, 32, 96, np.linspace(-20, 20, 9)),
    ("rgb S107 T160 36 yaws", 3, 107, 160, np.arange(0, 360, 10.0)),
    ("feat16 S107 T160 9 yaws", 16, 107, 160, np.linspace(-20, 20, 9)),
]
MIN_OVERLAP = 0.5


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time after one warm-up call; calls slower than 3 s are timed once."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    if first > 3.0:
        return 1000.0 * first
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def finish(n, stt, sxx, stx, st_sx, st_st, sx_sx, total):
    """The masked-NCC score from the overlap sums, as in rust/src/scan/dense.rs."""
    cov = stx - st_sx / n
    vt = stt - st_st / n
    vx = sxx - sx_sx / n
    flat = (vt <= FLAT_REL * stt) | (vx <= FLAT_REL * sxx) | (vt <= 0) | (vx <= 0)
    score = torch.where(flat, torch.zeros_like(cov), (cov / torch.sqrt(vt.clamp_min(1e-30) * vx.clamp_min(1e-30))).clamp(-1, 1))
    low = n < MIN_OVERLAP * total[:, None, None] * (1 - OVERLAP_TOL)
    return torch.where(low | (n <= 0), torch.full_like(score, -torch.inf), score)


def torch_conv(a: torch.Tensor, t: torch.Tensor, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """a (R, S, S) rotated weights, t (R, C, S, S) rotated features, x (C, H, W), m (H, W)."""
    r, c, s, _ = t.shape
    bw = a[:, None] * t
    cs = (bw * t).sum(1, keepdim=True)
    mm, mx = m[None, None], (m * x)[None]
    mx2 = (m * x * x).sum(0)[None, None]
    n = tf.conv2d(mm, a[:, None])[0]
    stt = tf.conv2d(mm, cs)[0]
    sxx = tf.conv2d(mx2, a[:, None])[0]
    stx = tf.conv2d(mx, bw)[0]
    st = tf.conv2d(mm, bw.reshape(r * c, 1, s, s))[0].reshape(r, c, *n.shape[1:])
    sx = tf.conv2d(mx.transpose(0, 1), a[:, None]).transpose(0, 1)  # channels as a batch: (R, C, U, V)
    return finish(n, stt, sxx, stx, (st * sx).sum(1), (st * st).sum(1), (sx * sx).sum(1), a.sum((1, 2)))


def torch_fft(a: torch.Tensor, t: torch.Tensor, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Same volume by rfft2 correlation (size H x W: valid offsets never wrap)."""
    r, c, s, _ = t.shape
    hh, ww = m.shape
    u, v = hh - s + 1, ww - s + 1
    size = (hh, ww)
    bw = a[:, None] * t
    cs = (bw * t).sum(1)
    f_t = torch.fft.rfft2(torch.cat([a[:, None], cs[:, None], bw], 1), s=size).conj()  # (R, C+2, ...)
    f_x = torch.fft.rfft2(torch.cat([m[None], (m * x * x).sum(0)[None], m * x], 0), s=size)  # (C+2, ...)
    fa, fc, fb = f_t[:, 0], f_t[:, 1], f_t[:, 2:]
    fm, fx2, fmx = f_x[0], f_x[1], f_x[2:]

    def inv(spec: torch.Tensor) -> torch.Tensor:
        return torch.fft.irfft2(spec, s=size)[..., :u, :v]

    n, stt, sxx = inv(fa * fm), inv(fc * fm), inv(fa * fx2)
    stx = inv((fb * fmx[None]).sum(1))
    st, sx = inv(fb * fm), inv(fa[:, None] * fmx[None])
    return finish(n, stt, sxx, stx, (st * sx).sum(1), (st * st).sum(1), (sx * sx).sum(1), a.sum((1, 2)))


def run_case(name, c, s, h, yaws_deg, repeats, rng) -> dict:
    t = rng.standard_normal((c, s, s)).astype(np.float32)
    tm = np.ones((s, s), np.float32)
    tm[: s // 3, : s // 4] = 0.0  # an unobserved corner, as in a BEV
    x = rng.standard_normal((c, h, h)).astype(np.float32)
    xm = (rng.random((h, h)) > 0.05).astype(np.float32)
    yaws = np.deg2rad(yaws_deg)
    rust = lambda method: _core.dense_scan(t, tm, x, xm, yaws, min_overlap=MIN_OVERLAP, method=method)  # noqa: E731
    # Torch inputs: the same centred features and rotations (not timed).
    t0 = centre_features(t, tm, True)
    rots = [rotate_template(t0, tm.astype(np.float64), float(y), s) for y in yaws]
    ta = torch.from_numpy(np.stack([w for _, w in rots]).astype(np.float32))
    tt = torch.from_numpy(np.stack([f for f, _ in rots]).astype(np.float32))
    tx = torch.from_numpy(centre_features(x, xm, True).astype(np.float32))
    txm = torch.from_numpy(xm)
    ref_vol = rust("fft")
    row = {"case": name, "C": c, "S": s, "H": h, "R": len(yaws)}
    row["rust_ms"] = median_ms(lambda: rust("auto"), repeats)
    row["rust_fft_ms"] = median_ms(lambda: rust("fft"), repeats)
    direct_cost = len(yaws) * (h - s + 1) ** 2 * s * s * (2 * c + 2)
    row["rust_direct_ms"] = median_ms(lambda: rust("direct"), 1) if direct_cost < 2e9 else None
    with torch.inference_mode():
        for key, fn in [("torch_conv2d_ms", torch_conv), ("torch_fft_ms", torch_fft)]:
            vol = fn(ta, tt, tx, txm).numpy()
            fin = np.isfinite(ref_vol)
            assert np.array_equal(np.isfinite(vol), fin), f"{name}: {key} -inf pattern differs"
            row[key.replace("_ms", "_maxdiff")] = float(np.abs(vol[fin] - ref_vol[fin]).max())
            row[key] = median_ms(lambda: fn(ta, tt, tx, txm), repeats)
    row["speedup_vs_best_torch"] = min(row["torch_conv2d_ms"], row["torch_fft_ms"]) / row["rust_ms"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="first three cases, 3 repeats")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    _core.set_num_threads(args.threads)
    cases = CASES[:3] if args.quick else CASES
    repeats = 3 if args.quick else args.repeats
    rng = np.random.default_rng(0)
    rows = [run_case(*case, repeats, rng) for case in cases]
    fmt = "{:<26} {:>9} {:>9} {:>10} {:>11} {:>9} {:>8}"
    print(fmt.format("case", "rust", "rust_fft", "rust_dir", "torch_conv", "torch_fft", "speedup"))
    for r in rows:
        d = "-" if r["rust_direct_ms"] is None else f"{r['rust_direct_ms']:.1f}"
        print(fmt.format(r["case"], f"{r['rust_ms']:.1f}", f"{r['rust_fft_ms']:.1f}", d, f"{r['torch_conv2d_ms']:.1f}",
                         f"{r['torch_fft_ms']:.1f}", f"{r['speedup_vs_best_torch']:.2f}x"))
    print("(ms, medians; torch volumes agree with Rust to max |diff| "
          f"{max(max(r['torch_conv2d_maxdiff'], r['torch_fft_maxdiff']) for r in rows):.1e})")
    print(json.dumps({"benchmark": "dense_scan", "threads": args.threads, "cases": rows,
                      "speedup_vs_best_torch": min(r["speedup_vs_best_torch"] for r in rows)}))


if __name__ == "__main__":
    main()
