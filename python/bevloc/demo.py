"""``bevloc demo``: lift a generated RGB-D frame to a bird's-eye view and draw it.

Renders the procedural scene of :mod:`bevloc.demo_scene` from a camera 1.5 m above the ground,
lifts its RGB (three float features) into the default grid with the Rust ``lift_bev``, and builds
an 8-frame temporal stack (``temporal_stack``) over a short straight-then-turning drive. Writes
``rgb.png``, ``depth.png``, ``bev.png`` and ``temporal_stack.png`` (atomically) into ``--out``.
BEV pictures are drawn with x (forward) up and y (left) to the left; the robot is the triangle.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from . import geometry
from ._atomic import atomic_path
from ._paths import output_dir
from .demo_scene import Camera, render
from .errors import ConfigError
from .grid import GridSpec

__all__ = ["add_arguments", "run", "run_demo", "demo_poses", "bev_image"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    parser.add_argument("--frames", type=int, default=8, help="frames in the temporal stack (default: 8)")


def demo_poses(frames: int) -> np.ndarray:
    """T_odom_base of a drive: 0.5 m per frame, straight for 3 frames, then turning left 4 deg per
    frame. (frames, 3) float64 [x, y, yaw]."""
    poses = np.zeros((frames, 3))
    for k in range(1, frames):
        yaw = poses[k - 1, 2]
        poses[k] = poses[k - 1] + [0.5 * math.cos(yaw), 0.5 * math.sin(yaw), math.radians(4.0) if k > 3 else 0.0]
    return poses


def _atomic_write(path: Path, write: Any) -> Path:
    """Call ``write(str(tmp_path))`` on a temporary file next to ``path`` (``atomic_path``)."""
    with atomic_path(path) as tmp:
        write(str(tmp))
    return path


def _save(fig: Any, path: Path) -> Path:
    return _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))


def bev_image(bev: np.ndarray, occupied: np.ndarray, empty: float = 0.15) -> np.ndarray:
    """A BEV (3, X, Y) of RGB in [0, 1] -> an (X, Y, 3) picture with x (forward) up and y (left)
    left: row 0 is the largest x, column 0 the largest y. Unoccupied cells are dark grey."""
    img = np.where(occupied[None], np.clip(bev, 0.0, 1.0), empty)
    return np.ascontiguousarray(img[:, ::-1, ::-1].transpose(1, 2, 0))


def _draw_bev(ax: Any, img: np.ndarray, grid: Any, title: str, robot: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    (x0, y0, _), (vx, vy, _) = grid.origin, grid.voxel_size
    x1, y1 = x0 + grid.shape[0] * vx, y0 + grid.shape[1] * vy
    ax.imshow(img, extent=(y1, y0, x0, x1), origin="upper", interpolation="nearest")
    x, y, yaw = robot
    tri = np.array([[0.9, 0.0], [-0.5, 0.5], [-0.5, -0.5]]) @ np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
    ax.fill(tri[:, 1] + y, tri[:, 0] + x, color="magenta", zorder=3)
    ax.set_xlim(y1, y0)
    ax.set_ylim(x0, x1)
    ax.set_xlabel("y (left) [m]")
    ax.set_ylabel("x (forward) [m]")
    ax.set_title(title, fontsize=9)


def run_demo(out: Path, frames: int = 8) -> list[Path]:
    """Render, lift and stack; write the four PNGs into ``out``; return their paths."""
    import cv2
    from matplotlib.figure import Figure

    out.mkdir(parents=True, exist_ok=True)
    cam, grid = Camera(), GridSpec()
    K, T = cam.K(), cam.T_base_cam()
    poses = demo_poses(frames)
    bevs, occs = [], []
    for k, pose in enumerate(poses):
        rgb, depth = render(cam, tuple(pose), seed=k)
        feats = np.ascontiguousarray(rgb.transpose(2, 0, 1), dtype=np.float32) / 255.0
        bev, occ = geometry.lift_bev(feats, depth, K, T, grid, max_depth=30.0)
        bevs.append(bev)
        occs.append(occ)
        if k == 0:
            first = (rgb, depth, bev, occ)
    rgb, depth, bev, occ = first
    written = [_atomic_write(out / "rgb.png", lambda tmp: cv2.imwrite(tmp, rgb[:, :, ::-1]) or _fail(tmp))]

    fig = Figure(figsize=(6.4, 4.4))
    ax = fig.subplots()
    im = ax.imshow(np.where(np.isfinite(depth), depth, np.nan), cmap="turbo", vmin=0, vmax=30)
    im.set_cmap(im.cmap.with_extremes(bad="black"))
    fig.colorbar(im, ax=ax, label="depth [m] (black: invalid / sky)")
    ax.set_title("depth (optical z)")
    written.append(_save(fig, out / "depth.png"))

    fig = Figure(figsize=(6, 6))
    _draw_bev(fig.subplots(), bev_image(bev, occ), grid, f"BEV of frame 0 ({occ.sum()} occupied cells)")
    written.append(_save(fig, out / "bev.png"))

    stack = geometry.temporal_stack(np.stack(bevs), poses, grid).reshape(frames, 3, *grid.bev_shape)
    seen = (np.abs(stack).sum(1) > 1e-6).astype(np.float32)
    fused = stack.sum(0) / np.maximum(seen.sum(0), 1.0)
    rel = geometry.relative_poses(poses)  # T_k_ref; the robot k seen from the reference frame:
    path = [(-c * x - s * y, s * x - c * y, -t) for (x, y, t), c, s in zip(rel, np.cos(rel[:, 2]), np.sin(rel[:, 2]))]
    cols = 3
    rows = math.ceil((frames + 1) / cols)
    fig = Figure(figsize=(3.3 * cols, 3.4 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for k in range(frames):
        _draw_bev(axes[k], bev_image(stack[k], seen[k] > 0), grid, f"frame {k}", path[k])
    _draw_bev(axes[frames], bev_image(fused, seen.sum(0) > 0), grid, "mean over the stack", path[-1])
    axes[frames].plot([p[1] for p in path], [p[0] for p in path], "m.-", lw=1)
    for ax in axes[frames + 1 :]:
        ax.axis("off")
    fig.suptitle(f"temporal stack: {frames} frames warped into the last (reference) frame, {frames * 3} channels")
    written.append(_save(fig, out / "temporal_stack.png"))
    return written


def _fail(tmp: str) -> None:
    raise OSError(f"could not encode {tmp}")


def run(args: argparse.Namespace) -> int:
    if args.frames < 1:
        raise ConfigError(f"--frames: expected >= 1, got {args.frames}")
    output_dir(args.out)
    for p in run_demo(args.out, args.frames):
        print(f"wrote {p}")
    return 0
