"""Benchmark of the map tiling kernels: Rust chips vs an OpenCV ``warpAffine`` loop.

A batch of 256 chips at random positions and headings on a 4096 x 4096 RGB uint8 map (smooth
synthetic texture), S = 64 and the paper's cell size S = 32, plus a float32 map and the real
NAIP tile (4 bands) when ``../shared/data`` is present. The OpenCV loop does one ``warpAffine``
per chip with ``dsize = (S, S)`` (so it also computes only the chip) into a preallocated uint8
batch: no validity mask and no float conversion, which favours OpenCV. Both run with the same
thread count (default 2). Prints a table, then as the last line one JSON object; the headline
``chips_per_s`` / ``opencv_chips_per_s`` / ``speedup_vs_opencv`` are the S = 64 uint8 case.

    python benchmarks/bench_maps.py [--repeats N] [--threads N] [--batch N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

import bevloc
from bevloc import _core
# the test oracles live in the repository's tests/reference/, outside the package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference.tiling import chip_affine  # noqa: E402

DATA = Path(os.environ.get("BEVLOC_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")


def median_s(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (pool start, page faults)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def synthetic_map(size: int, dtype: type) -> np.ndarray:
    """Smooth RGB texture: low-resolution noise upsampled bilinearly (fields and blobs)."""
    rng = np.random.default_rng(0)
    coarse = rng.uniform(0, 255, (size // 16, size // 16, 3)).astype(np.float32)
    img = cv2.resize(coarse, (size, size), interpolation=cv2.INTER_LINEAR)
    img += rng.normal(0, 8, img.shape).astype(np.float32)
    img = np.clip(img, 0, 255)
    return img.astype(np.uint8) if dtype == np.uint8 else (img / 255.0).astype(np.float32)


def opencv_loop(image: np.ndarray, centers: np.ndarray, yaws: np.ndarray, size: int, out: np.ndarray) -> None:
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    for b in range(len(centers)):
        m = chip_affine((centers[b, 0], centers[b, 1]), float(yaws[b]), size)
        cv2.warpAffine(image, m, (size, size), dst=out[b], flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def case(name: str, image: np.ndarray, size: int, batch: int, repeats: int) -> tuple[str, float, float]:
    rng = np.random.default_rng(size)
    h, w = image.shape[:2]
    centers = np.column_stack([rng.uniform(size, w - size, batch), rng.uniform(size, h - size, batch)])
    yaws = rng.uniform(-np.pi, np.pi, batch)
    out = np.empty((batch, size, size, image.shape[2]), image.dtype)
    rust = median_s(lambda: _core.extract_chips(image, centers, yaws, size), repeats)
    ocv = median_s(lambda: opencv_loop(image, centers, yaws, size, out), repeats)
    return name, batch / rust, batch / ocv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21, help="timed runs per case (median reported)")
    parser.add_argument("--threads", type=int, default=2, help="threads for Rust and for OpenCV")
    parser.add_argument("--batch", type=int, default=256, help="chips per batch")
    args = parser.parse_args()
    bevloc.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)

    rgb8 = synthetic_map(4096, np.uint8)
    rows = [
        case("4096^2 RGB u8, S = 64", rgb8, 64, args.batch, args.repeats),
        case("4096^2 RGB u8, S = 32 (paper cell)", rgb8, 32, args.batch, args.repeats),
        case("4096^2 RGB f32, S = 64", synthetic_map(4096, np.float32), 64, args.batch, args.repeats),
    ]
    naip = sorted((DATA / "naip").glob("*.tif")) if (DATA / "naip").is_dir() else []
    if naip:
        from bevloc.maps import load_map

        rows.append(case(f"NAIP {naip[0].name[:-4]} (4 band u8), S = 64", np.asarray(load_map(naip[0]).image), 64, args.batch, args.repeats))

    print(f"{args.batch} chips per batch, {args.threads} threads (Rust and OpenCV {cv2.__version__}), median of {args.repeats} runs")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (timings on a busy machine are pessimistic)")
    print(f"{'case':46s} {'rust chips/s':>13s} {'opencv chips/s':>15s} {'speedup':>8s}")
    for name, r, o in rows:
        print(f"{name:46s} {r:13.0f} {o:15.0f} {r / o:7.2f}x")
    head, s32, f32 = rows[0], rows[1], rows[2]
    result = {
        "chips_per_s": round(head[1], 1),
        "opencv_chips_per_s": round(head[2], 1),
        "speedup_vs_opencv": round(head[1] / head[2], 3),
        "s32_chips_per_s": round(s32[1], 1),
        "s32_speedup_vs_opencv": round(s32[1] / s32[2], 3),
        "f32_speedup_vs_opencv": round(f32[1] / f32[2], 3),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
