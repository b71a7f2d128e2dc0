"""Benchmark the synthetic-world renderer (`bevloc._core.Scene`).

Builds a procedural 1 km x 1 km forest world (2 m height raster, 0.25 m albedo, 0.5 m shadow
raster, ~30k trees/bushes/rocks and a few buildings, a trail along y = 500 m), then times
512 x 384 camera frames along the trail and one orthographic map tile. Prints a human summary
and, as the last line, a JSON object (the benchmarks' convention).

    python benchmarks/bench_render.py [--objects 30000] [--frames 20] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import cv2
import numpy as np

from bevloc import _core


def build_world(size: float, n_objects: int, seed: int = 0) -> tuple[_core.Scene, np.ndarray]:
    """A forest world; returns the scene and the trail centre line y(x) sampled per metre."""
    rng = np.random.default_rng(seed)
    hres, ares, sres = 2.0, 0.25, 0.5
    n = int(size / hres)
    r, c = np.mgrid[0:n, 0:n]
    height = (3.0 * np.sin(c / 17.0) + 2.0 * np.cos(r / 23.0) + 0.4 * np.sin(r / 3.1 + c / 4.3)).astype(np.float32)
    na = int(size / ares)
    coarse = rng.uniform(0.75, 1.25, (na // 64, na // 64)).astype(np.float32)
    patch = cv2.resize(coarse, (na, na), interpolation=cv2.INTER_CUBIC)[..., None]
    albedo = np.clip(np.array([72, 96, 48], np.float32) * patch, 0, 255).astype(np.uint8)
    xs = np.arange(0.0, size, 1.0)
    trail = size / 2 + 8.0 * np.sin(xs / 40.0)
    rows = ((size - trail) / ares).astype(int)
    for x, row in zip(xs, rows):
        c0 = int(x / ares)
        albedo[max(row - 6, 0):row + 6, c0:c0 + 4] = (128, 108, 84)

    xy = rng.uniform(0, size, (int(n_objects * 1.05), 2))
    xy = xy[np.abs(xy[:, 1] - np.interp(xy[:, 0], xs, trail)) > 3.5][:n_objects]
    m = len(xy)
    probe = _core.Scene(height, hres, albedo, ares, np.zeros((0, 12), np.float32))
    z = probe.height_at(xy)
    kind = rng.random(m)
    objs = np.zeros((m, 12), np.float32)
    objs[:, 1:3], objs[:, 3] = xy, z
    t = kind < 0.7  # trees
    objs[t, 0] = 0
    objs[t, 4] = rng.uniform(1.5, 4.0, t.sum())
    objs[t, 5] = rng.uniform(2.0, 4.5, t.sum())
    objs[t, 6] = rng.uniform(3.0, 8.0, t.sum())
    objs[t, 7:10] = np.array([0.18, 0.32, 0.12]) * rng.uniform(0.8, 1.2, (t.sum(), 3))
    objs[t, 10] = rng.uniform(0.12, 0.35, t.sum())
    objs[t, 11] = rng.uniform(0.4, 0.9, t.sum())
    bsh = (kind >= 0.7) & (kind < 0.92)  # bushes
    objs[bsh, 0], objs[bsh, 4] = 1, rng.uniform(0.4, 1.3, bsh.sum())
    objs[bsh, 5] = objs[bsh, 4] * 0.8
    objs[bsh, 7:10], objs[bsh, 10], objs[bsh, 11] = (0.22, 0.35, 0.15), 0.8, 0.7
    rk = kind >= 0.92  # rocks
    objs[rk, 0], objs[rk, 4] = 1, rng.uniform(0.2, 0.8, rk.sum())
    objs[rk, 5] = objs[rk, 4] * 0.7
    objs[rk, 7:10], objs[rk, 10], objs[rk, 11] = (0.45, 0.44, 0.42), 0.6, 0.5
    houses = np.array([[2, x, y, probe.height_at(np.array([[x, y]]))[0], 5, 4, 4, 0.5, 0.3, 0.25, yaw, 0]
                       for x, y, yaw in rng.uniform([50, 50, 0], [size - 50, size - 50, np.pi], (5, 3))], np.float32)
    objs = np.concatenate([objs, houses])

    sun = np.array([0.35, -0.45, 0.82])
    sun /= np.linalg.norm(sun)
    shadow = np.ones((int(size / sres),) * 2, np.float32)
    el = np.arcsin(sun[2])
    off = -sun[:2] / np.linalg.norm(sun[:2]) / np.tan(el)
    for o in objs[objs[:, 0] == 0]:
        cx, cy = o[1] + off[0] * (o[6] + o[5]), o[2] + off[1] * (o[6] + o[5])
        cv2.circle(shadow, (int(cx / sres), int((size - cy) / sres)), int(o[4] / sres), 0.2, -1)
    scene = _core.Scene(height, hres, albedo, ares, objs, sun_dir=sun, shadow=shadow)
    return scene, trail


def camera_poses(scene: _core.Scene, trail: np.ndarray, frames: int) -> list[np.ndarray]:
    poses = []
    for x in np.linspace(50, len(trail) - 50, frames):
        i = int(x)
        y = trail[i]
        yaw = np.arctan2(trail[i + 1] - trail[i], 1.0)
        z = float(scene.height_at(np.array([[x, y]]))[0]) + 1.55
        p = np.radians(6.0)
        fwd = np.array([np.cos(yaw) * np.cos(p), np.sin(yaw) * np.cos(p), -np.sin(p)])
        right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, np.cross(fwd, right), fwd, (x, y, z)
        poses.append(T)
    return poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=30000, help="number of objects (default 30000)")
    parser.add_argument("--frames", type=int, default=20, help="camera frames to time (default 20)")
    parser.add_argument("--threads", type=int, default=2, help="kernel threads (default 2)")
    parser.add_argument("--ortho", type=int, default=2000, help="ortho tile edge in pixels at 0.3 m/px (default 2000)")
    args = parser.parse_args()
    _core.set_num_threads(args.threads)

    t0 = time.perf_counter()
    scene, trail = build_world(1000.0, args.objects)
    t_world = time.perf_counter() - t0
    W, H = 512, 384
    f = 0.5 * W / np.tan(np.radians(40.0))
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    poses = camera_poses(scene, trail, args.frames)
    scene.render_camera(poses[0], K, W, H)  # warm-up
    ms, cpu, sky = [], [], []
    for T in poses:
        t0, c0 = time.perf_counter(), time.process_time()
        _, depth = scene.render_camera(T, K, W, H, 80.0)
        ms.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))  # all threads: robust to a loaded machine
        sky.append(float(np.isinf(depth).mean()))
    t0 = time.perf_counter()
    scene.render_ortho(300.0, 700.0, args.ortho, args.ortho, 0.3)
    ortho_s = time.perf_counter() - t0
    out = {
        "objects": scene.num_objects,
        "threads": args.threads,
        "frame": f"{W}x{H}",
        "camera_ms_per_frame_mean": float(np.mean(ms)),
        "camera_ms_per_frame_median": float(np.median(ms)),
        "camera_ms_per_frame_min": float(np.min(ms)),
        "camera_cpu_ms_per_frame": float(np.mean(cpu)),
        "sky_fraction": float(np.mean(sky)),
        "ortho_px": args.ortho * args.ortho,
        "ortho_s": ortho_s,
        "ortho_us_per_px": 1e6 * ortho_s / args.ortho ** 2,
        "world_build_s": t_world,
    }
    load = os.getloadavg()[0]
    print(f"1 km world, {out['objects']} objects (built in {t_world:.1f} s); machine: {os.cpu_count()} cores, load {load:.1f}")
    print(f"camera {W}x{H}: {out['camera_ms_per_frame_mean']:.1f} ms/frame mean, {out['camera_ms_per_frame_median']:.1f} median, "
          f"{out['camera_ms_per_frame_min']:.1f} min on {args.threads} threads ({out['sky_fraction']:.0%} sky); "
          f"CPU {out['camera_cpu_ms_per_frame']:.1f} ms/frame over all threads")
    print(f"ortho: {args.ortho}x{args.ortho} px at 0.3 m in {ortho_s:.2f} s ({out['ortho_us_per_px']:.2f} us/px)")
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


if __name__ == "__main__":
    main()
