"""Correlation volumes over (yaw, x, y) and their statistics, on the Rust kernels of ``_core``.

Layouts follow ``rust/src/lib.rs``: a BEV template is ``(C, X, Y)`` with axis 0 along the robot's
+x (forward) and axis 1 along +y (left); the target is a map-aligned raster in the same layout
(axis 0 east, axis 1 north). A yaw (rad) rotates the template counter-clockwise: a template whose
forward axis points north matches at ``yaw = +pi/2``. Volumes are ``(R, U, V)``: one plane per yaw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from .. import _core
from ..errors import EmptyInputError, InvalidValueError, ShapeError

__all__ = [
    "DenseScanConfig",
    "VolumeStats",
    "chip_scores",
    "dense_scan",
    "fuse_volumes",
    "offset_centres",
    "paper_weights",
    "volume_stats",
    "volume_stats_from_prob",
]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class DenseScanConfig:
    """Options of :func:`dense_scan` (dense mode, beyond the paper: no value there)."""

    #: "ncc": masked normalised cross-correlation in [-1, 1] (classical RGB); "dot": masked mean
    #: dot product (learned, L2-normalised features)
    normalize: Literal["ncc", "dot"] = "ncc"
    #: offsets whose valid overlap is below this fraction of the template's weight score -inf
    min_overlap: float = 0.5
    #: side S of the square canvas the template is rotated on; None = max(h, w) (corners beyond
    #: S/2 from the centre are cut by non-quarter-turn rotations; pass ~1.42 * max(h, w) to keep all)
    canvas: int | None = None
    #: "fft", "direct" or "auto" (the cheaper by an operation count); all give the same scores
    method: Literal["auto", "fft", "direct"] = "auto"


def dense_scan(
    template: F32,
    template_mask: F32,
    target: F32,
    target_mask: F32,
    yaws: F64,
    config: DenseScanConfig = DenseScanConfig(),
) -> F32:
    """Score the template at every offset and yaw of the target.

    Args:
        template: ``(C, h, w)`` float32 BEV features (robot frame, FLU).
        template_mask: ``(h, w)`` float32 weights in [0, 1] (0 = no data; features there ignored).
        target: ``(C, H, W)`` float32 map-aligned features (axis 0 east, axis 1 north).
        target_mask: ``(H, W)`` float32 weights in [0, 1].
        yaws: ``(R,)`` float64 template yaws, rad, CCW.
    Returns:
        ``(R, H - S + 1, W - S + 1)`` float32; entry ``[r, u, v]`` scores the template rotated by
        ``yaws[r]`` with its centre on target index ``(u + (S-1)/2, v + (S-1)/2)`` (see
        :func:`offset_centres`); ``-inf`` where the overlap is below ``min_overlap``.
    """
    return _core.dense_scan(
        template, template_mask, target, target_mask, yaws,
        normalize=config.normalize, min_overlap=config.min_overlap, canvas=config.canvas, method=config.method,
    )


def offset_centres(target_shape: Sequence[int], template_shape: Sequence[int], canvas: int | None = None) -> tuple[F64, F64]:
    """Target index coordinates (axis 0, axis 1) of the template centre for each offset of
    :func:`dense_scan`: ``(U,)`` and ``(V,)`` float64 (half-integers for even canvases)."""
    h, w = int(template_shape[-2]), int(template_shape[-1])
    s = max(h, w) if canvas is None else int(canvas)
    hh, ww = int(target_shape[-2]), int(target_shape[-1])
    if hh < s or ww < s:
        raise ShapeError(f"target_shape: expected at least ({s}, {s}) (the canvas), got ({hh}, {ww})")
    c = (s - 1) / 2.0
    return np.arange(hh - s + 1, dtype=np.float64) + c, np.arange(ww - s + 1, dtype=np.float64) + c


def chip_scores(ground: F32, chips: F32) -> F32:
    """Chip mode: ``ground (D,)`` float32 embedding ``E_G`` dotted with ``chips (R, X, Y, D)``
    float32 aerial-chip embeddings -> ``(R, X, Y)`` float32 scores."""
    return _core.chip_scores(ground, chips)


@dataclass(frozen=True)
class VolumeStats:
    """Statistics of a (R, X, Y) volume; positions in the units/frame of ``xs``, ``ys``."""

    prob: F64  #: (R, X, Y) probabilities summing to 1
    mean: F64  #: (2,) probability-weighted (x, y)
    cov: F64  #: (2, 2) sum_i p_i (x_i - mu)(x_i - mu)^T
    yaw_mean: float  #: circular mean, rad in (-pi, pi]
    yaw_var: float  #: sum_i p_i wrap(yaw_i - yaw_mean)^2, rad^2
    yaw_marginal: F64  #: (R,) p(yaw)
    xy_marginal: F64  #: (X, Y) p(x, y)
    peak_index: npt.NDArray[np.int64]  #: (k, 3) (r, i, j) of the peaks, best first
    peak_xyyaw: F64  #: (k, 3) (x, y, yaw) of the peaks
    peak_score: F32  #: (k,) raw scores of the peaks
    peak_prob: F64  #: (k,) probabilities of the peak cells


def volume_stats(
    scores: F32, xs: F64, ys: F64, yaws: F64, temperature: float, top_k: int = 5, nms_radius: int = 1
) -> VolumeStats:
    """Softmax of ``scores / temperature`` over the whole volume (``-inf`` -> probability 0), the
    top-k peaks (best yaw per position, then greedy suppression of positions within
    ``nms_radius`` cells), mean, covariance and marginals.

    Args:
        scores: ``(R, X, Y)`` float32 (NaN / +inf refused; all ``-inf`` refused).
        xs, ys: ``(X,)``, ``(Y,)`` float64 coordinates of the cells (e.g. world easting/northing, m).
        yaws: ``(R,)`` float64, rad.
        temperature: > 0, in score units.
    """
    if top_k < 0 or nms_radius < 0:
        raise InvalidValueError(f"top_k, nms_radius: must be >= 0, got {top_k}, {nms_radius}")
    d = _core.volume_stats(scores, xs, ys, yaws, float(temperature), int(top_k), int(nms_radius))
    return VolumeStats(**d)


def volume_stats_from_prob(prob: npt.NDArray[np.floating], xs: F64, ys: F64, yaws: F64, top_k: int = 5, nms_radius: int = 1) -> VolumeStats:
    """:func:`volume_stats` of a probability volume (e.g. from :func:`fuse_volumes`): its
    softmax at temperature 1 of ``log(prob)`` is ``prob`` renormalised."""
    p = np.asarray(prob, dtype=np.float64)
    if p.size and (not np.all(np.isfinite(p)) or np.any(p < 0)):
        raise InvalidValueError("prob: must be finite and >= 0")
    with np.errstate(divide="ignore"):
        logp = np.log(p).astype(np.float32)
    return volume_stats(logp, xs, ys, yaws, 1.0, top_k, nms_radius)


def paper_weights(k: int, top3_mass: float = 0.7) -> F64:
    """Fusion weights of the k best coarse matches (best first): the top 3 share ``top3_mass``
    (the paper: 70 %) equally, the others share the rest; k <= 3 gives equal weights."""
    if k < 1:
        raise InvalidValueError(f"k: must be >= 1, got {k}")
    if not 0.0 < top3_mass <= 1.0:
        raise InvalidValueError(f"top3_mass: must be in (0, 1], got {top3_mass}")
    if k <= 3:
        return np.full(k, 1.0 / k)
    return np.concatenate([np.full(3, top3_mass / 3.0), np.full(k - 3, (1.0 - top3_mass) / (k - 3))])


def fuse_volumes(volumes: Sequence[npt.NDArray[np.floating]], weights: Sequence[float] | npt.NDArray[np.floating]) -> F64:
    """Weighted mixture ``sum_k w_k P_k / sum_k w_k`` of probability volumes on the same
    (yaw, x, y) grid: each ``(R, X, Y)``, finite and >= 0. Returns ``(R, X, Y)`` float64, which
    sums to 1 when every input does."""
    if len(volumes) == 0:
        raise EmptyInputError("volumes: must not be empty")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (len(volumes),):
        raise ShapeError(f"weights: expected shape ({len(volumes)},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise InvalidValueError(f"weights: must be finite, >= 0 and not all 0, got {w.tolist()}")
    shape = np.shape(volumes[0])
    if len(shape) != 3:
        raise ShapeError(f"volumes[0]: expected shape (R, X, Y), got {shape}")
    out = np.zeros(shape, dtype=np.float64)
    for k, (v, wk) in enumerate(zip(volumes, w)):
        a = np.asarray(v, dtype=np.float64)
        if a.shape != shape:
            raise ShapeError(f"volumes[{k}]: expected shape {shape} (that of volumes[0]), got {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise InvalidValueError(f"volumes[{k}]: probabilities must be finite and >= 0")
        out += wk * a
    return out / w.sum()
