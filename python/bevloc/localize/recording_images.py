"""The images a rerun recording (``recording``) draws for a registration, as numpy arrays (no
rerun): the matched BEV, the scanned volume as colours, and covariance ellipses.

Image layouts: a BEV (X forward, Y left) is shown forward up, left on the left; a classical volume
(``ScanVolume.frame == "map"``: U east, V north) north up, east right; a learned one (``"body"``:
U forward, V left at the window yaw) forward up.
"""

from __future__ import annotations

import math

import numpy as np

from ..types import ScanVolume

__all__ = ["BevPca", "bev_image", "colourmap", "ellipse", "volume_image"]


def ellipse(mean: np.ndarray, cov: np.ndarray, k: float, n: int = 48) -> np.ndarray:
    """(n + 1, 2) points of the k-sigma ellipse of a 2-D covariance around ``mean``."""
    lam, vec = np.linalg.eigh(np.asarray(cov, dtype=np.float64)[:2, :2])
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1) * (k * np.sqrt(np.maximum(lam, 0.0)))
    return mean[None] + circle @ vec.T


def colourmap(values: np.ndarray) -> np.ndarray:
    """(H, W) float -> (H, W, 3) uint8 viridis over min..max of the finite values; black elsewhere."""
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    out = np.zeros((*v.shape, 3), dtype=np.uint8)
    if ok.any():
        lo, hi = float(v[ok].min()), float(v[ok].max())
        t = (v[ok] - lo) / (hi - lo) if hi > lo else np.full(int(ok.sum()), 0.5)
        out[ok] = (colormaps["viridis"](t)[:, :3] * 255.0 + 0.5).astype(np.uint8)
    return out


class BevPca:
    """The first three principal components of the learned window's ground BEV features, fitted at
    the first window with data and kept, so that colours mean the same throughout a run."""

    def __init__(self) -> None:
        self.fit: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None  #: (mean, basis, 2 %, 98 %)

    def image(self, window) -> np.ndarray:
        """(nx, ny, 3) in [0, 1]: the ``LearnedGround`` window's BEV features (warped into the newest
        frame, averaged over the frames with data) projected on the three components."""
        from .. import geometry

        b, p = window.bevs()
        bevs = np.ascontiguousarray(b, dtype=np.float32)
        poses = p.astype(np.float64)
        # the Rust temporal stack, as the ONNX backend runs it (no torch needed): (B*C, nx, ny)
        stacked = geometry.temporal_stack(bevs, poses, window.backend.cfg.ground.grid)
        f = stacked.reshape(len(bevs), -1, *stacked.shape[1:]).astype(np.float64)  # (B, C, nx, ny)
        has = np.abs(f).sum(axis=1) > 0  # (B, nx, ny)
        cnt = has.sum(axis=0)
        mean = f.sum(axis=0) / np.maximum(cnt, 1)[None]  # (C, nx, ny)
        occ = cnt > 0
        x = mean[:, occ].T  # (N, C)
        if self.fit is None and len(x) >= 3:
            mu = x.mean(axis=0)
            _, _, vt = np.linalg.svd(x - mu, full_matrices=False)
            basis = vt[:3].T
            basis = basis * np.sign(basis[np.abs(basis).argmax(axis=0), range(basis.shape[1])])  # sign: largest loading > 0
            y = (x - mu) @ basis
            self.fit = (mu, basis, np.percentile(y, 2, axis=0), np.percentile(y, 98, axis=0))
        img = np.zeros((*occ.shape, 3))
        if self.fit is not None and len(x):
            mu, basis, lo, hi = self.fit
            y = (x - mu) @ basis
            y = np.pad(y, ((0, 0), (0, 3 - y.shape[1]))) if y.shape[1] < 3 else y
            img[occ] = np.clip((y - lo) / np.maximum(hi - lo, 1e-9), 0.0, 1.0) if len(lo) == 3 else 0.5
        return img


def bev_image(scan: ScanVolume, window, pca: BevPca) -> np.ndarray:
    """(nx, ny, 3) uint8, forward up: the coloured BEV the scan matched (classical) or, without
    one, the PCA of the window's BEV features (learned)."""
    if scan.bev is not None:
        colour, weight = scan.bev
        img = np.clip(colour.transpose(1, 2, 0), 0.0, 1.0) * (weight[..., None] > 0)
    else:
        img = pca.image(window)
    # BEV (X forward, Y left) -> image rows = reversed X (forward up), cols = reversed Y (left on the left)
    return (np.ascontiguousarray(img[::-1, ::-1]) * 255.0 + 0.5).astype(np.uint8)


def volume_image(scan: ScanVolume) -> np.ndarray:
    """The scan as colours (``colourmap``): map frame, the best score over yaw at each offset,
    north up; body frame, the position volume (index 0), forward up."""
    if scan.frame == "map":
        v = np.asarray(scan.volume)
        best = np.where(np.isfinite(v), v, -np.inf).max(axis=0)  # (U east, V north)
        img = best.T[::-1]  # rows = reversed V (north up), cols = U (east right)
    else:
        img = np.asarray(scan.volume[0])[::-1, ::-1]  # (U forward, V left) -> forward up, left on the left
    return colourmap(img)
