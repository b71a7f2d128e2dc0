"""The classical registration's scan in numpy and OpenCV: target crop, masked NCC volume, statistics.

Definitions are those of ``rust/src/tiling`` and ``rust/src/scan`` (the same numbers up to float32
rounding; see ``tests/test_reference.py`` for the tolerances):

* **Target** (``target_crop``): the map-aligned crop of ``S`` cells of ``cell`` metres around the
  prior, ``crop[i, j]`` = the map at world ``prior + ((i + 0.5 - S/2) cell, (j + 0.5 - S/2) cell)``
  (axis 0 east, axis 1 north), bilinear; a sample is valid when its whole bilinear footprint lies
  on valid map pixels (inside the image, not nodata). One ``cv2.warpAffine`` of the pixels the
  crop needs, with the validity as a 4th channel.
* **Rotation** (``rotate_template``): the template on an ``S x S`` canvas rotated CCW by ``yaw``
  about the canvas centre ``(S - 1) / 2``: ``out[c + d] = in[c + R(-yaw) d]``. The multiples of 90
  degrees are exact ``np.rot90`` turns, only the residual angle in (-45, 45] degrees is
  interpolated (bilinear, ``cv2.warpAffine``), mask-normalised so that empty cells never bleed.
* **Masked NCC** (``ncc_volume``): with overlap weights ``w_p = a_p m_{p+(u,v)}`` (rotated template
  weight times target mask) and ``n = sum_p w_p``, the score of offset ``(u, v)`` is
  ``sum_c cov_c / sqrt(sum_c var_t,c sum_c var_x,c)`` of the per-channel-centred colours over the
  overlap; a side whose overlap variance is below 1e-4 of its second moment scores 0, an offset
  whose ``n`` is below ``min_overlap`` of the template's weight scores ``-inf``. The ten weighted
  sums per yaw are correlations, computed by ``cv2.dft`` with the target's five spectra shared by
  every yaw.
* **Statistics** (``volume_stats``): softmax of ``score / T`` over the whole volume, the mean and
  covariance of the position, the circular mean and variance of the yaw, greedy peaks.
"""

from __future__ import annotations

import math
import cv2
import numpy as np
import numpy.typing as npt

from ..errors import OutOfBoundsError
from ..maps.aerial import Georeferenced
from ..matching.volume import VolumeStats

__all__ = ["ncc_volume", "rotate_template", "split_yaw", "target_crop", "volume_stats"]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
Spectrum = np.ndarray  #: a ``cv2.dft`` spectrum (CCS-packed float32, the padded image's shape)

#: a sample is valid when invalid map pixels carry less than this share of its bilinear weight
MASK_TOLERANCE = 1e-6
#: relative tolerance of the overlap threshold (FFT sums carry ~1e-6 relative rounding)
OVERLAP_TOL = 1e-4
#: a side whose overlap variance is below this fraction of its second moment is flat (scores 0)
FLAT_REL = 1e-4
_LINEAR = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP


def target_crop(aerial_map: Georeferenced, xy: npt.ArrayLike, size: int, cell: float) -> tuple[F32, F32]:
    """The map-aligned crop of ``size`` x ``size`` cells of ``cell`` m centred at world ``xy`` (2,):
    colours ``(3, S, S)`` float32 in [0, 1] (the first three bands / 255; 0 where invalid) and the
    validity ``(S, S)`` float32 (1 / 0). ``OutOfBoundsError`` when ``xy`` lies off the map."""
    p = np.asarray(xy, np.float64).reshape(1, 2)
    if not aerial_map.contains(p)[0]:
        raise OutOfBoundsError(f"xy = ({p[0, 0]:.3f}, {p[0, 1]:.3f}) m lies outside the map: {aerial_map.describe_bounds()}")
    uc, vc = aerial_map.world_to_pixel(p)[0]
    k = cell / aerial_map.resolution  # map pixels per crop cell
    lo, hi = (0.5 - size / 2) * k, (size - 0.5 - size / 2) * k  # first / last sample offset
    u0, v0 = math.floor(uc + lo) - 1, math.floor(vc - hi) - 1
    u1, v1 = math.ceil(uc + hi) + 2, math.ceil(vc - lo) + 2
    img, ok = aerial_map.read_window(u0, v0, u1, v1)  # zero / invalid off the image
    src = np.empty((*ok.shape, 4), np.float32)
    src[..., :3] = img[..., :3]
    src[..., 3] = ok
    # crop (row i, column j) samples window (u, v) = (uc - u0 + lo + k i, vc - v0 - lo - k j)
    M = np.array([[0.0, k, uc - u0 + lo], [-k, 0.0, vc - v0 - lo]])
    out = cv2.warpAffine(src, M, (size, size), flags=_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    valid = out[..., 3] >= 1.0 - MASK_TOLERANCE
    colour = np.where(valid[..., None], out[..., :3], np.float32(0.0)) / np.float32(255.0)
    return np.ascontiguousarray(colour.transpose(2, 0, 1)), valid.astype(np.float32)


def split_yaw(yaw: float) -> tuple[int, float]:
    """``yaw = k pi/2 + residual`` with ``k`` in 0..3 quarter turns and the residual in
    (-pi/4, pi/4] (below 1e-9 rad: exactly 0)."""
    k = math.ceil(yaw / (math.pi / 2) - 0.5)
    residual = yaw - k * (math.pi / 2)
    return k % 4, 0.0 if abs(residual) < 1e-9 else residual


def rotate_template(features: F32, mask: F32, yaw: float, canvas: int | None = None) -> tuple[F32, F32]:
    """Rotate channel-last ``features (h, w, C)`` (C <= 3) with weights ``mask (h, w)`` CCW by
    ``yaw`` rad onto an ``S x S`` canvas (``S = max(h, w)`` by default; ``S - h``, ``S - w`` even).
    Returns the mask-normalised features ``(S, S, C)`` (0 where the weight is 0) and the weights
    ``(S, S)``, float32."""
    h, w, c = features.shape
    s = max(h, w) if canvas is None else int(canvas)
    oi, oj = (s - h) // 2, (s - w) // 2
    stack = np.zeros((s, s, c + 1), np.float32)  # (mask * features, mask): one warp for all
    m = np.where(mask > 0, mask, np.float32(0.0))
    stack[oi : oi + h, oj : oj + w, :c] = features * m[..., None]
    stack[oi : oi + h, oj : oj + w, c] = m
    k, residual = split_yaw(float(yaw))
    if residual != 0.0:
        ctr = (s - 1) / 2.0
        cs, sn = math.cos(residual), math.sin(residual)
        M = np.array([[cs, -sn, ctr * (1 - cs + sn)], [sn, cs, ctr * (1 - cs - sn)]])
        stack = cv2.warpAffine(stack, M, (s, s), flags=_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        stack = stack.reshape(s, s, c + 1)
    stack = np.rot90(stack, k, axes=(0, 1))
    weight = np.ascontiguousarray(stack[..., c])
    feats = np.divide(stack[..., :c], weight[..., None], out=np.zeros((s, s, c), np.float32), where=weight[..., None] > 0)
    return feats, weight


def _prepare(features: F32, mask: F32) -> F32:
    """``(C, h, w)`` -> channel-last ``(h, w, C)`` float32: zero where the mask is 0, each channel
    minus its mask-weighted mean (NCC is invariant to it; it keeps the float32 sums conditioned)."""
    f = features.transpose(1, 2, 0).astype(np.float64)
    m = mask.astype(np.float64)
    keep = m > 0
    total = m.sum()
    mean = (np.where(keep[..., None], f, 0.0) * m[..., None]).sum(axis=(0, 1)) / total if total > 0 else 0.0
    return np.where(keep[..., None], f - mean, 0.0).astype(np.float32)


class _Spectra:
    """Correlations with one image size by ``cv2.dft``: ``corr(t, x)[u, v] = sum_p t[p] x[p + (u, v)]``
    for the ``(U, V)`` offsets where ``t`` lies inside ``x``."""

    def __init__(self, shape: tuple[int, int], side: int) -> None:
        self.h, self.w = shape
        self.p, self.q = cv2.getOptimalDFTSize(self.h), cv2.getOptimalDFTSize(self.w)
        self.u, self.v = self.h - side + 1, self.w - side + 1

    def forward(self, img: F32) -> Spectrum:
        pad = np.zeros((self.p, self.q), np.float32)
        pad[: img.shape[0], : img.shape[1]] = img
        return cv2.dft(pad, nonzeroRows=img.shape[0])

    @staticmethod
    def product(f_t: Spectrum, f_x: Spectrum) -> Spectrum:
        """The spectrum of ``corr(t, x)``: ``F(x) conj(F(t))``."""
        return cv2.mulSpectrums(f_x, f_t, 0, conjB=True)

    def inverse(self, spectrum: Spectrum) -> F64:
        out = cv2.idft(spectrum, flags=cv2.DFT_SCALE | cv2.DFT_REAL_OUTPUT, nonzeroRows=self.u)
        return np.asarray(out[: self.u, : self.v], np.float64)

    def corr(self, f_t: Spectrum, f_x: Spectrum) -> F64:
        return self.inverse(self.product(f_t, f_x))


def ncc_volume(template: F32, template_mask: F32, target: F32, target_mask: F32, yaws: npt.ArrayLike,
               min_overlap: float = 0.5, canvas: int | None = None) -> F32:
    """Masked NCC of the template rotated by each yaw at every offset of the target.

    Args:
        template: ``(C, h, w)`` float32 BEV colours (body frame FLU); ``template_mask``: ``(h, w)``
            weights in [0, 1].
        target: ``(C, H, W)`` float32 map-aligned colours (axis 0 east, axis 1 north);
            ``target_mask``: ``(H, W)`` weights in [0, 1].
        yaws: ``(R,)`` template yaws, rad, CCW.
    Returns:
        ``(R, H - S + 1, W - S + 1)`` float32: entry ``[r, u, v]`` scores the rotated template with
        its centre on target index ``(u + (S-1)/2, v + (S-1)/2)``; ``-inf`` below the overlap.
    """
    t0, x = _prepare(template, template_mask), _prepare(target, target_mask)
    c = x.shape[2]
    s = max(template.shape[1:]) if canvas is None else int(canvas)
    m, tmask = target_mask.astype(np.float32), template_mask.astype(np.float32)
    sp = _Spectra(m.shape, s)
    f_m = sp.forward(m)
    f_mx = [sp.forward(m * x[..., ch]) for ch in range(c)]
    f_mxx = sp.forward((m[..., None] * x * x).sum(axis=2))
    yaws = np.atleast_1d(np.asarray(yaws, np.float64))
    out = np.empty((len(yaws), sp.u, sp.v), np.float32)
    for r, yaw in enumerate(yaws):
        t, a = rotate_template(t0, tmask, float(yaw), s)
        at = a[..., None] * t
        f_a, f_att = sp.forward(a), sp.forward((at * t).sum(axis=2))
        f_at = [sp.forward(np.ascontiguousarray(at[..., ch])) for ch in range(c)]
        n, stt, sxx = sp.corr(f_a, f_m), sp.corr(f_att, f_m), sp.corr(f_a, f_mxx)
        f_tx = sp.product(f_at[0], f_mx[0])
        for ft, fx in zip(f_at[1:], f_mx[1:]):
            f_tx = f_tx + sp.product(ft, fx)
        stx = sp.inverse(f_tx)  # sum_c corr(a t_c, m x_c): one inverse for all channels
        st = [sp.corr(ft, f_m) for ft in f_at]
        sx = [sp.corr(f_a, fx) for fx in f_mx]
        with np.errstate(invalid="ignore", divide="ignore"):
            cov = stx - sum(a_ * b_ for a_, b_ in zip(st, sx)) / n
            vt = stt - sum(a_ * a_ for a_ in st) / n
            vx = sxx - sum(b_ * b_ for b_ in sx) / n
            flat = (vt <= FLAT_REL * stt) | (vx <= FLAT_REL * sxx) | (vt <= 0) | (vx <= 0)
            score = np.where(flat, 0.0, np.clip(cov / np.sqrt(np.where(flat, 1.0, vt * vx)), -1.0, 1.0))
        low = ~(n >= min_overlap * float(a.astype(np.float64).sum()) * (1 - OVERLAP_TOL)) | (n <= 0)
        out[r] = np.where(low, -np.inf, score)
    return out


def volume_stats(scores: F32, xs: F64, ys: F64, yaws: F64, temperature: float, top_k: int = 5,
                 nms_radius: int = 1) -> VolumeStats:
    """Softmax of ``scores (R, X, Y) / temperature`` (``-inf`` -> 0) with the position mean and
    covariance in the units of ``xs (X,)``, ``ys (Y,)``, the circular yaw mean and variance, and
    the ``top_k`` peaks (best yaw per position; each kept peak suppresses the positions within
    ``nms_radius`` cells, Chebyshev; ties go to the lower flat index)."""
    s = scores.astype(np.float64)
    finite = np.isfinite(s)
    p = np.where(finite, np.exp((np.where(finite, s, 0.0) - s[finite].max()) / temperature), 0.0)
    p /= p.sum()
    xy = p.sum(axis=0)
    yaw_m = p.sum(axis=(1, 2))
    px, py = xy.sum(axis=1), xy.sum(axis=0)
    mean = np.array([px @ xs, py @ ys])
    dx, dy = xs - mean[0], ys - mean[1]
    cxy = dx @ xy @ dy
    cov = np.array([[px @ dx**2, cxy], [cxy, py @ dy**2]])
    yaw_mean = math.atan2(float(yaw_m @ np.sin(yaws)), float(yaw_m @ np.cos(yaws)))
    yaw_mean = math.pi if yaw_mean == -math.pi else yaw_mean
    wrapped = np.mod(yaws - yaw_mean + math.pi, 2 * math.pi) - math.pi
    yaw_var = float(yaw_m @ np.where(wrapped == -math.pi, math.pi, wrapped) ** 2)
    best, arg = scores.max(axis=0), scores.argmax(axis=0)  # argmax: the first (lowest) yaw of a tie
    left = best.astype(np.float64)
    peaks: list[tuple[int, int, int]] = []
    while len(peaks) < top_k:
        k = int(np.argmax(left))
        i, j = divmod(k, left.shape[1])
        if left[i, j] == -np.inf:
            break
        peaks.append((int(arg[i, j]), i, j))
        left[max(0, i - nms_radius) : i + nms_radius + 1, max(0, j - nms_radius) : j + nms_radius + 1] = -np.inf
    idx = np.array(peaks, np.int64).reshape(-1, 3)
    r, i, j = idx[:, 0], idx[:, 1], idx[:, 2]
    return VolumeStats(
        prob=p, mean=mean, cov=cov, yaw_mean=yaw_mean, yaw_var=yaw_var, yaw_marginal=yaw_m, xy_marginal=xy,
        peak_index=idx, peak_xyyaw=np.stack([xs[i], ys[j], yaws[r]], axis=1).reshape(-1, 3),
        peak_score=scores[r, i, j].astype(np.float32), peak_prob=p[r, i, j],
    )
