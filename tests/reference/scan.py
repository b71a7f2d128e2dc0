"""Brute-force numpy references of ``bevloc._core``'s scan kernels (tests and benchmarks only).

Written for clarity, not speed: explicit loops over yaws and offsets, the template rotated by
``scipy.ndimage.affine_transform`` over the full angle (no quarter-turn split), f64 sums. The
definitions (overlap threshold, flat-variance rule, peak suppression) are those documented in
``rust/src/scan/``.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

OVERLAP_TOL = 1e-4
FLAT_REL = 1e-4


def rotate_template(template: np.ndarray, mask: np.ndarray, yaw: float, canvas: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotate ``template (C, h, w)`` and ``mask (h, w)`` CCW by ``yaw`` about the centre of an
    ``S x S`` canvas: ``out[c + d] = in[c + R(-yaw) d]``; bilinear, zero outside, mask-normalised.
    Returns features ``(C, S, S)`` and weights ``(S, S)``, float64."""
    c, h, w = template.shape
    s = canvas
    oi, oj = (s - h) // 2, (s - w) // 2
    m = np.zeros((s, s))
    m[oi:oi + h, oj:oj + w] = mask
    mf = np.zeros((c, s, s))
    mf[:, oi:oi + h, oj:oj + w] = np.where(mask > 0, template, 0.0) * mask
    ctr = (s - 1) / 2.0
    cs, sn = np.cos(yaw), np.sin(yaw)
    rot_inv = np.array([[cs, sn], [-sn, cs]])  # R(-yaw)
    offset = np.array([ctr, ctr]) - rot_inv @ np.array([ctr, ctr])

    def warp(a: np.ndarray) -> np.ndarray:
        return ndimage.affine_transform(a, rot_inv, offset=offset, order=1, mode="grid-constant", cval=0.0)

    wr = warp(m)
    fr = np.stack([warp(mf[k]) for k in range(c)])
    fr = np.where(wr > 0, fr / np.where(wr > 0, wr, 1.0), 0.0)
    return fr, wr


def centre_features(f: np.ndarray, m: np.ndarray, centre: bool) -> np.ndarray:
    """Zero features under a zero mask; for NCC subtract each channel's weighted mean."""
    f = np.where(m[None] > 0, f, 0.0).astype(np.float64)
    if centre and m.sum() > 0:
        f = f - (f * m[None]).sum(axis=(1, 2), keepdims=True) / m.sum()
        f = np.where(m[None] > 0, f, 0.0)
    return f


def dense_scan(template, template_mask, target, target_mask, yaws, normalize="ncc", min_overlap=0.5, canvas=None) -> np.ndarray:
    """Reference of ``_core.dense_scan``: ``(R, H - S + 1, W - S + 1)`` float64."""
    c, h, w = template.shape
    s = max(h, w) if canvas is None else canvas
    _, hh, ww = target.shape
    ncc = normalize == "ncc"
    t0 = centre_features(template, template_mask, ncc)
    x = centre_features(target, target_mask, ncc)
    xm = target_mask.astype(np.float64)
    out = np.empty((len(yaws), hh - s + 1, ww - s + 1))
    for r, yaw in enumerate(yaws):
        t, a = rotate_template(t0, template_mask.astype(np.float64), float(yaw), s)
        total = a.sum()
        for u in range(hh - s + 1):
            for v in range(ww - s + 1):
                wt = a * xm[u:u + s, v:v + s]
                n = wt.sum()
                if not (n >= min_overlap * total * (1 - OVERLAP_TOL)) or n <= 0:
                    out[r, u, v] = -np.inf
                    continue
                xp = x[:, u:u + s, v:v + s]
                stx = (wt * t * xp).sum()
                if not ncc:
                    out[r, u, v] = stx / n
                    continue
                st = (wt * t).sum(axis=(1, 2))
                sx = (wt * xp).sum(axis=(1, 2))
                stt, sxx = (wt * t * t).sum(), (wt * xp * xp).sum()
                cov = stx - (st * sx).sum() / n
                vt = stt - (st * st).sum() / n
                vx = sxx - (sx * sx).sum() / n
                if vt <= FLAT_REL * stt or vx <= FLAT_REL * sxx or vt <= 0 or vx <= 0:
                    out[r, u, v] = 0.0
                else:
                    out[r, u, v] = np.clip(cov / np.sqrt(vt * vx), -1.0, 1.0)
    return out


def chip_scores(ground: np.ndarray, chips: np.ndarray) -> np.ndarray:
    """Reference of ``_core.chip_scores``: explicit loop over the chips."""
    r, nx, ny, _ = chips.shape
    out = np.empty((r, nx, ny))
    for a in range(r):
        for i in range(nx):
            for j in range(ny):
                out[a, i, j] = float(np.dot(chips[a, i, j].astype(np.float64), ground.astype(np.float64)))
    return out


def wrap(a):
    """Into (-pi, pi], the package's convention (``bevloc.types.wrap_angle``)."""
    w = (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi
    return np.where(w <= -np.pi, np.pi, w)


def volume_stats(scores, xs, ys, yaws, temperature, top_k, nms_radius=1) -> dict:
    """Reference of ``_core.volume_stats`` (same keys)."""
    s = scores.astype(np.float64)
    valid = np.isfinite(s)
    p = np.where(valid, np.exp((np.where(valid, s, 0.0) - s[valid].max()) / temperature), 0.0)
    p /= p.sum()
    xy = p.sum(axis=0)
    yaw_m = p.sum(axis=(1, 2))
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    mu = np.array([(xy * gx).sum(), (xy * gy).sum()])
    d = np.stack([gx - mu[0], gy - mu[1]], axis=-1)
    cov = np.einsum("ij,ija,ijb->ab", xy, d, d)
    ym = np.arctan2((yaw_m * np.sin(yaws)).sum(), (yaw_m * np.cos(yaws)).sum())
    yv = (yaw_m * wrap(np.asarray(yaws) - ym) ** 2).sum()
    # Peaks: best yaw per position, greedy suppression in a (2 rad + 1)^2 window.
    best = s.max(axis=0)
    arg = s.argmax(axis=0)
    order = sorted(((best[i, j], i * s.shape[2] + j) for i in range(s.shape[1]) for j in range(s.shape[2]) if np.isfinite(best[i, j])),
                   key=lambda t: (-t[0], t[1]))
    sup = np.zeros(best.shape, bool)
    peaks = []
    for _, k in order:
        if len(peaks) >= top_k:
            break
        i, j = divmod(k, s.shape[2])
        if sup[i, j]:
            continue
        peaks.append((arg[i, j], i, j))
        sup[max(0, i - nms_radius):i + nms_radius + 1, max(0, j - nms_radius):j + nms_radius + 1] = True
    idx = np.array(peaks, dtype=np.int64).reshape(-1, 3)
    return {
        "prob": p, "mean": mu, "cov": cov, "yaw_mean": float(ym), "yaw_var": float(yv),
        "yaw_marginal": yaw_m, "xy_marginal": xy, "peak_index": idx,
        "peak_xyyaw": np.array([[xs[i], ys[j], yaws[r]] for r, i, j in idx]).reshape(-1, 3),
        "peak_score": np.array([scores[r, i, j] for r, i, j in idx], dtype=np.float32),
        "peak_prob": np.array([p[r, i, j] for r, i, j in idx]),
    }
