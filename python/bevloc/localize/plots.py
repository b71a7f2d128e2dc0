"""Pictures of a localization run: the trajectory over the aerial map, and correlation volumes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..maps import AerialMap

__all__ = ["plot_trajectory", "plot_volume"]


def _save(fig, path: Path) -> Path:
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return Path(path)


def _finish(fig, ax, im, title: str, path: Path) -> Path:
    """Colour bar on ``ax``, the title, save (atomically) and close."""
    import matplotlib.pyplot as plt

    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(title)
    fig.tight_layout()
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


def plot_trajectory(path: Path, m: AerialMap, tracks: dict[str, np.ndarray], registrations: np.ndarray | None = None, margin_m: float = 40.0) -> Path:
    """Tracks ({label: (N, 2) world xy}) over the map crop that holds them, north up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = np.concatenate([t for t in tracks.values() if len(t)])
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    uv_lo = m.world_to_pixel(np.array([[lo[0], hi[1]]]))[0]
    uv_hi = m.world_to_pixel(np.array([[hi[0], lo[1]]]))[0]
    u0, v0 = (int(max(0, np.floor(c))) for c in uv_lo)
    u1, v1 = int(min(m.width, np.ceil(uv_hi[0]) + 1)), int(min(m.height, np.ceil(uv_hi[1]) + 1))
    fig, ax = plt.subplots(figsize=(8, 8))
    if u1 > u0 and v1 > v0:
        crop = m.read_window(u0, v0, u1, v1)[0][:, :, :3]
        tl = m.pixel_to_world(np.array([[u0 - 0.5, v0 - 0.5]]))[0]
        br = m.pixel_to_world(np.array([[u1 - 0.5, v1 - 0.5]]))[0]
        ax.imshow(crop, extent=(tl[0], br[0], br[1], tl[1]), interpolation="nearest")
    colours = {"ground truth": "white", "GPS": "white", "odometry": "orange", "BEVLoc": "red"}
    for label, t in tracks.items():
        if len(t):
            ax.plot(t[:, 0], t[:, 1], "-", lw=1.6, label=label, color=colours.get(label))
    if registrations is not None and len(registrations):
        ax.plot(registrations[:, 0], registrations[:, 1], ".", ms=3, color="cyan", label="accepted registrations")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    crs = m.crs.to_string() if m.crs is not None else "map frame"
    ax.set_xlabel(f"easting (m, {crs})")
    ax.set_ylabel("northing (m)")
    ax.legend(loc="best", fontsize=8)
    ax.ticklabel_format(useOffset=False, style="plain")
    fig.tight_layout()
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


def plot_volume(path: Path, colour: np.ndarray, weight: np.ndarray, scores: np.ndarray, title: str, score: str = "NCC") -> Path:
    """The local BEV (x forward = up) and the best score over yaw at each offset (east = right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    # BEV (3, X, Y): X forward -> up, Y left -> left: rows = reversed X, cols = reversed Y
    img = np.clip(colour.transpose(1, 2, 0), 0, 1) * (weight[..., None] > 0)
    axes[0].imshow(img[::-1, ::-1], interpolation="nearest")
    axes[0].set_title("local BEV (forward up)")
    best = np.where(np.isfinite(scores), scores, np.nan).max(axis=0) if np.isfinite(scores).any() else np.zeros(scores.shape[1:])
    # volume (U east, V north) -> image rows = reversed V, cols = U
    im = axes[1].imshow(best.T[::-1], cmap="viridis", interpolation="nearest")
    axes[1].set_title(f"max {score} over yaw (north up)")
    return _finish(fig, axes[1], im, title, path)


def plot_fine_volume(path: Path, chip: np.ndarray, scores: np.ndarray, half_width_m: float, title: str) -> Path:
    """Learned mode: the robot-aligned aerial chip at the registration (forward up; (3, S, S) in
    [0, 1], BEV layout) and the unrotated fine volume ``scores`` (U forward, V left) around it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    # BEV layout (axis 1 forward, axis 2 left) -> image rows = reversed forward, cols = reversed left
    axes[0].imshow(np.clip(chip.transpose(1, 2, 0), 0, 1)[::-1, ::-1], interpolation="nearest")
    axes[0].set_title("aerial chip at the estimate (forward up)")
    vol = np.where(np.isfinite(scores), scores, np.nan)
    h = half_width_m
    im = axes[1].imshow(vol[::-1, ::-1], cmap="viridis", interpolation="nearest", extent=(h, -h, -h, h))
    axes[1].set_xlabel("left (m)")
    axes[1].set_ylabel("forward (m)")
    axes[1].set_title("E_AF . E_G at yaw 0 (forward up)")
    return _finish(fig, axes[1], im, title, path)
