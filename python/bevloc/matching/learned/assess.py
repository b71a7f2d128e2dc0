"""Step 3 of the learned matching: from the scanned fine windows to one registration — the window
fusion, the heading measurement, the unobserved (ridge) axes and the outlier tests.

Fusion: the volumes become one distribution over world positions: ``p ∝ w_k exp(score / T)`` over
every window's unrotated lattice, with ``T`` the temperature calibrated on the validation split
(``bevloc.train.calibrate``); its mean is the registration and
``Sigma = sum_i p_i (x_i - mu)(x_i - mu)^T`` (plus a floor) its covariance, in the world frame.

Heading (beyond the paper, ``yaw_mode="estimate"``, the default): the rotated chips near the peak
also measure the yaw. The trained fine network scores every chip within about 8 degrees of the
true heading alike and falls off steeply beyond 10 degrees, so the softmax mean over the scanned
yaws (+-30 degrees every 5 by default) is the centre of that plateau; when it is more than
``yaw_rescan_deg`` from the prior's heading, the position volume is rescanned at the nearest
scanned yaw (``fine``), so a drifting odometry heading no longer rotates every scan. The
registration reports that yaw; only with ``yaw_factor`` does it carry a variance and become a yaw
factor in the fusion (on by default, see ``LearnedConfig.yaw_factor``). ``yaw_mode="test"`` is the
paper's: the rotated chips only reject.

Unobserved axes (beyond the paper, ``ridge_ratio``): along a trail the fine scores often do not
fall off inside the window, so the softmax mean along the trail is the window's centre, i.e. the
prior, and its spread is only the window's size; fused at 5 Hz, such registrations hold the
estimate where it already is. An axis of the covariance whose variance reaches ``ridge_ratio`` of
a uniform distribution's over the scanned extent is marked unobserved and given ``ridge_sigma_m``:
the registration then constrains the position across the trail only, as a degenerate scan match
does (Zhang et al., "On degeneracy of optimization-based state estimation problems", ICRA 2016).
With both axes unobserved it is rejected ("flat").

Outlier tests: the paper's rotated-chip test (in estimate mode it counts only yaws beyond the
plateau), a second mode (a local maximum at least ``mode_separation_m`` away, separated from the
peak by a valley, scoring within ``min_peak_margin`` of it), the spread (``max_sigma_m``) and,
optionally, a peak on the window's border (``reject_edge_peak``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ...types import Registration, RegistrationDiagnostics, ScanVolume, wrap_angle
from .config import LearnedConfig

if TYPE_CHECKING:
    from .fine import FineWindow

__all__ = ["assess", "covariance_floor", "fuse_windows", "yaw_softmax"]


def yaw_softmax(yaws: np.ndarray, s: np.ndarray, temperature: float) -> tuple[float, float]:
    """Mean offset from ``yaws[0]`` (rad) and variance (rad^2) of ``p ∝ exp(s / T)`` over the
    scanned yaws with a finite score. The fine network scores every yaw within about 8 deg of
    the truth alike and falls steeply beyond 10 deg, so this mean is the centre of the plateau."""
    ok = np.isfinite(s)
    d = wrap_angle(yaws[ok] - yaws[0])
    p = np.exp((s[ok] - s[ok].max()) / temperature)
    p /= p.sum()
    mean = float(p @ d)
    return mean, float(p @ (d - mean) ** 2)


def covariance_floor(cfg: LearnedConfig, yaw: float) -> np.ndarray:
    """The covariance floor (2, 2) m^2, world frame, for a registration at heading ``yaw``:
    ``covariance_floor_m`` on both axes plus ``along_track_floor_m`` along the heading."""
    c, s = math.cos(yaw), math.sin(yaw)
    fwd = np.array([c, s])
    return np.eye(2) * cfg.covariance_floor_m**2 + np.outer(fwd, fwd) * cfg.along_track_floor_m**2


def fuse_windows(wins: list[FineWindow], temperature: float, cfg: LearnedConfig) -> tuple[np.ndarray, np.ndarray, int]:
    """The windows' unrotated volumes as one distribution ``p ∝ w_k exp(score / T)`` over their
    world lattice points -> (mean (2,), covariance (2, 2) + the floor at the first window's
    heading, the number of unobserved axes (``ridge_ratio``)), world frame, m."""
    pts = np.concatenate([w.points[0].reshape(-1, 2) for w in wins])
    sc = np.concatenate([w.scores[0].ravel() for w in wins])
    logw = np.concatenate([np.full(w.scores[0].size, math.log(max(w.weight, 1e-12))) for w in wins])
    logits = sc / temperature + logw
    p = np.exp(logits - logits.max())
    p /= p.sum()
    mu = p @ pts
    d = pts - mu
    cov = (d * p[:, None]).T @ d
    unobserved = 0
    if cfg.ridge_ratio > 0:
        lam, vec = np.linalg.eigh(cov)
        for k in range(2):
            proj = d @ vec[:, k]
            half = 0.5 * float(proj.max() - proj.min())
            if half > 0 and lam[k] >= cfg.ridge_ratio * half**2 / 3.0:
                lam[k] = cfg.ridge_sigma_m**2
                unobserved += 1
        cov = (vec * lam) @ vec.T
    return mu, cov + covariance_floor(cfg, float(wins[0].yaws[0])), unobserved


def assess(cfg: LearnedConfig, temperature: float, stamp: float, wins: list[FineWindow], how: str, coverage: float,
           prior_xy: np.ndarray, prior_yaw: float, chip_geometry=None) -> Registration:
    """The registration the scanned ``wins`` give: fusion, the outlier tests and the diagnostics
    (the best window's volume; ``chip_geometry`` cuts its chip for pictures)."""
    if not wins:
        return Registration.rejected(stamp, prior_xy, prior_yaw, "no search window lies on the map")
    mu, cov, unobserved = fuse_windows(wins, temperature, cfg)
    pts = np.concatenate([w.points[0].reshape(-1, 2) for w in wins])
    sc = np.concatenate([w.scores[0].ravel() for w in wins])
    ib = int(np.argmax(sc))
    best = float(sc[ib])
    second = _second_mode(cfg, wins, pts[ib])
    # the paper's outlier test: rotated chips near the peak must not beat it. With a yaw estimate,
    # "rotated" means beyond the fine network's yaw plateau around the window's yaw
    plateau = math.radians(cfg.yaw_rescan_deg) if cfg.yaw_mode == "estimate" else 0.0
    near_rot = []
    for w in wins:
        rot = np.abs(wrap_angle(w.yaws - w.yaws[0])) > plateau + 1e-9
        if rot.any():
            near = np.hypot(*(w.points[rot] - pts[ib]).transpose(3, 0, 1, 2)) <= 2.0
            near_rot.append(float(w.scores[rot][near].max(initial=-np.inf)))
    rot_best = max(near_rot) if near_rot else -np.inf
    contrast = best - rot_best
    lam = np.linalg.eigvalsh(cov)  # ascending; the unobserved axes are the largest
    sigma_max = float(np.sqrt(lam[len(lam) - 1 - unobserved])) if unobserved < 2 else math.inf
    bw = wins[max(range(len(wins)), key=lambda k: float(wins[k].scores[0].max()))]
    scan = ScanVolume(bw.scores, "body", bw.center, bw.yaws, cfg.fine_step_m, chip_geometry=chip_geometry)
    yaw, yaw_var = float(prior_yaw), None
    if cfg.yaw_mode == "estimate":
        yaw, yaw_var = _yaw_measurement(cfg, temperature, bw)
        if not cfg.yaw_factor:
            yaw_var = None
    reason = "ok"
    if cfg.reject_edge_peak and _edge_peak(wins, ib):
        reason = "edge: the peak lies on the border of the scanned window"
    elif best - second < cfg.min_peak_margin:
        reason = f"ambiguous: peak margin {best - second:.3f} < {cfg.min_peak_margin}"
    elif contrast < cfg.min_yaw_contrast:
        reason = f"rotated match: yaw contrast {contrast:.3f} < {cfg.min_yaw_contrast}"
    elif unobserved == 2:
        reason = "flat: the scores do not fall off across the window on any axis"
    elif sigma_max > cfg.max_sigma_m:
        reason = f"spread {sigma_max:.1f} m > {cfg.max_sigma_m} m"
    k = cfg.covariance_inflation
    return Registration(
        stamp=float(stamp), x=float(mu[0]), y=float(mu[1]), yaw=yaw, covariance=cov * k,
        yaw_variance=None if yaw_var is None else yaw_var * k,
        score=best, accepted=reason == "ok", reason=reason,
        extras={"search": how, "windows": len(wins), "second_peak": second, "yaw_contrast": contrast,
                "peak_xy": pts[ib].tolist(), "sigma_max": sigma_max, "unobserved_axes": unobserved, "coverage": coverage,
                "temperature": temperature},
        diagnostics=RegistrationDiagnostics(scan=scan),
    )


def _edge_peak(wins: list[FineWindow], ib: int) -> bool:
    """Whether flat index ``ib`` (over the windows' unrotated lattices, in order) is on the
    border of its window."""
    for w in wins:
        n = w.scores[0].size
        if ib < n:
            iu, iv = np.unravel_index(ib, w.scores[0].shape)
            nu, nv = w.scores[0].shape
            return bool(iu in (0, nu - 1) or iv in (0, nv - 1)) and min(nu, nv) > 2
        ib -= n
    return False


def _yaw_measurement(cfg: LearnedConfig, temperature: float, w: FineWindow) -> tuple[float, float]:
    """Heading (rad) and its variance (rad^2) from the scores of each scanned yaw near the
    window's peak (within 2 m): ``p ∝ exp(score / T)`` over the yaws, its mean and spread, plus
    ``yaw_sigma_floor_deg`` in quadrature."""
    iu, iv = np.unravel_index(int(np.argmax(w.scores[0])), w.scores[0].shape)
    near = np.hypot(*(w.points - w.points[0, iu, iv]).transpose(3, 0, 1, 2)) <= 2.0
    mean, var = yaw_softmax(w.yaws, np.where(near, w.scores, -np.inf).reshape(len(w.yaws), -1).max(axis=1), temperature)
    return float(wrap_angle(w.yaws[0] + mean)), var + math.radians(cfg.yaw_sigma_floor_deg) ** 2


def _second_mode(cfg: LearnedConfig, wins: list[FineWindow], best_xy: np.ndarray) -> float:
    """The best local maximum of the unrotated volumes farther than ``mode_separation_m`` from
    ``best_xy`` and, in the best point's own window, separated from it by a ``mode_valley``
    deep valley (-1 when there is none)."""
    from scipy.ndimage import maximum_filter

    second = -1.0
    for w in wins:
        v = w.scores[0]
        d = np.hypot(*(w.points[0] - best_xy).transpose(2, 0, 1))
        peaks = (v >= maximum_filter(v, size=3, mode="constant", cval=-np.inf)) & np.isfinite(v)
        jb = np.unravel_index(int(np.argmin(d)), d.shape)
        own = d[jb] <= 1e-6 and cfg.mode_valley > 0  # the best point is in this window
        for iu, iv in zip(*np.nonzero(peaks & (d > cfg.mode_separation_m))):
            if float(v[iu, iv]) > second and (not own or _valley(cfg.mode_valley, v, jb, (iu, iv))):
                second = float(v[iu, iv])
    return second


def _valley(depth: float, v: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether the scores ``v`` on the segment between lattice points ``a`` and ``b`` (nearest
    points) dip ``depth`` (``mode_valley``) below the lower end: two modes rather than one ridge."""
    n = 2 * max(abs(b[0] - a[0]), abs(b[1] - a[1])) + 1
    t = np.linspace(0.0, 1.0, n)
    su, sv = np.rint(a[0] + t * (b[0] - a[0])).astype(int), np.rint(a[1] + t * (b[1] - a[1])).astype(int)
    low = min(float(v[a]), float(v[b]))
    return bool(v[su, sv].min() <= low - depth)
