"""Bag write / read throughput of bevloc.io at the synthetic camera's size (512 x 384, 10 Hz).

Writes a bag of N frames (JPEG colour, 16UC1 depth, 5 odometry + 5 GPS messages per frame) in
each storage, then streams it back through ``BagReader``. Prints a table, then one JSON line
(``*_write_ms`` / ``*_read_ms`` per frame, ``*_kb`` per frame on disk).

    python benchmarks/bench_io.py --frames 100
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from bevloc.io import BagReader, BagWriter


def _scene(h: int, w: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A smooth textured colour image and a ground-plane-like depth with noise and holes."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    rgb = np.stack([128 + 80 * np.sin(xx / (9 + 4 * c) + yy / 13) for c in range(3)], -1)
    rgb = np.clip(rgb + rng.normal(0, 6, rgb.shape), 0, 255).astype(np.uint8)
    with np.errstate(divide="ignore"):
        depth = np.where(yy > h / 2, 1.2 * 230 / (yy - h / 2 + 1e-3), np.nan).astype(np.float32)
    depth[(depth > 40) | (depth < 2.5)] = np.nan
    depth *= (1 + 0.01 * rng.standard_normal(depth.shape)).astype(np.float32)
    return rgb, depth


def _write(path: Path, frames: int, h: int, w: int, **kw: object) -> float:
    rng = np.random.default_rng(0)
    K = np.array([[230.0, 0, w / 2 - 0.5], [0, 230.0, h / 2 - 0.5], [0, 0, 1]])
    scenes = [_scene(h, w, rng) for _ in range(frames)]  # distinct noise: no free compression
    start = time.perf_counter()
    with BagWriter(path, **kw) as wr:
        wr.write_tf_static([("base_link", "cam", np.eye(4))])
        for i in range(frames):
            t = 1e9 + 0.1 * i
            rgb, depth = scenes[i]
            wr.write_camera_info("/multisense/left/image_rect_color/camera_info", t, K, w, h, "cam")
            wr.write_image("/multisense/left/image_rect_color", t, rgb, "cam", compressed=True)
            wr.write_depth("/multisense/depth", t, depth, "cam", encoding="16UC1")
            for k in range(5):
                wr.write_odometry("/odometry/filtered_odom", t + 0.02 * k, (0.2 * i, 0.0, 0.01 * i))
                wr.write_navsat("/gps/fix", t + 0.02 * k, 40.4, -79.9, 300.0, np.eye(3))
    return (time.perf_counter() - start) * 1e3 / frames


def _read(path: Path, frames: int) -> float:
    start = time.perf_counter()
    with BagReader(path) as reader:
        n = sum(1 for _ in reader)
    if n != frames:
        raise RuntimeError(f"{path}: read {n} frames, wrote {frames}")
    return (time.perf_counter() - start) * 1e3 / frames


def _size(path: Path) -> int:
    return path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=512)
    args = ap.parse_args()
    cases = {
        "ros1": ({}, "b.bag"),
        "ros1_lz4": ({"compression": "lz4"}, "c.bag"),
        "mcap": ({"ros2": True}, "m"),
        "sqlite3": ({"ros2": True, "storage": "sqlite3"}, "s"),
    }
    out: dict[str, float] = {}
    tmp = Path(tempfile.mkdtemp(prefix="bevloc-bench-io-"))
    try:
        print(f"{args.frames} frames {args.width} x {args.height}; load average {os.getloadavg()[0]:.1f}")
        print(f"{'storage':10s} {'write ms/frame':>15s} {'read ms/frame':>14s} {'kB/frame':>9s}")
        for name, (kw, fname) in cases.items():
            path = tmp / fname
            wms = _write(path, args.frames, args.height, args.width, **kw)
            rms = _read(path, args.frames)
            kb = _size(path) / args.frames / 1e3
            print(f"{name:10s} {wms:15.2f} {rms:14.2f} {kb:9.1f}")
            out.update({f"{name}_write_ms": wms, f"{name}_read_ms": rms, f"{name}_kb": kb})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps({k: round(v, 2) for k, v in out.items()}))


if __name__ == "__main__":
    main()
