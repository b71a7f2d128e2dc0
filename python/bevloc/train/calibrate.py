"""Calibrating the learned registration's softmax temperature on a validation split.

The temperature ``T`` of ``p ∝ exp(score / T)`` sets how wide the registration covariance is. It is
chosen on the *validation* trajectories (never the test ones) so that the covariance is
consistent: each validation window is registered from a prior drawn around its ground truth
(``prior_sigma_m``, the spread of a tracked estimate), and ``T`` is the grid value whose share of
registrations with NEES ``e^T Sigma^-1 e`` inside the 95 % chi-square(2) bound (5.991) is closest
to 95 %. Registrations that the temperature-independent tests reject (ambiguous peak, rotated
match) are left out, as the localizer leaves them out. The covariance is the volume's full one
(no axis marked unobserved, whatever ``ridge_ratio`` says).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from ..matching.learned import LearnedConfig, LearnedMatcher
from .samples import TrainSamples, collate
from .validate import query_indices

__all__ = ["CalibrationResult", "calibrate_temperature", "CHI2_2_95"]

CHI2_2_95 = 5.991464547107979  #: 95 % quantile of chi-square with 2 degrees of freedom


@dataclass(frozen=True)
class CalibrationResult:
    temperature: float  #: the chosen T
    temperatures: list[float]  #: the grid
    inside_95: list[float]  #: share of NEES <= 5.991 per grid value
    mean_nees: list[float]  #: mean NEES per grid value
    queries: int  #: windows registered
    used: int  #: windows that passed the temperature-independent tests
    fine_rmse_m: float  #: RMSE of the registrations at the chosen T, m


@torch.no_grad()
def calibrate_temperature(
    model, samples: TrainSamples, cfg: LearnedConfig | None = None, max_queries: int = 80, prior_sigma_m: float = 2.0,
    temperatures: tuple[float, ...] = (0.005, 0.01, 0.02, 0.03, 0.05, 0.07, 0.1, 0.15, 0.2, 0.3), seed: int = 0,
) -> CalibrationResult:
    """Choose the temperature on ``samples`` (a validation split); see the module docstring."""
    model.eval()
    # the full covariance is what the temperature is calibrated for: an axis marked unobserved
    # (``ridge_ratio``) would count every registration as consistent along it
    base = replace(cfg or LearnedConfig(), ridge_ratio=0.0)
    matchers: dict[int, LearnedMatcher] = {}  # one per map (a pooled multi-place split has several)
    rng = np.random.default_rng(seed)
    wins_all, gts = [], []
    idx = query_indices(len(samples), max_queries)
    for k in idx:
        amap = samples.map_of(int(k)) if hasattr(samples, "map_of") else samples.map
        if id(amap) not in matchers:
            matchers[id(amap)] = LearnedMatcher(amap, model, base, temperature=temperatures[0])
        matcher = matchers[id(amap)]
        b = collate([samples[int(k)]])
        n, w = b["images"].shape[:2]
        T = b["T_base_cam"][:, None].expand(n, w, 4, 4)
        e_g = model.ground(b["images"], b["depth"], b["K"], T, b["odom"])[0]
        gt = b["gt"][0, -1].numpy()
        prior = gt[:2] + rng.normal(0.0, prior_sigma_m, 2)
        wins, how = matcher.windows(e_g, prior, float(gt[2]), prior_sigma_m)
        reg = matcher.assess(0.0, wins, how, 1.0, prior, float(gt[2]))
        if reg.accepted or reg.reason.startswith("spread"):
            wins_all.append((matcher, wins))
            gts.append(gt[:2])
    inside, mean_nees, errs = [], [], []
    for t in temperatures:
        nees = []
        e_t = []
        for (matcher, wins), gt in zip(wins_all, gts):
            mu, cov, _ = matcher.fuse(wins, t)
            e = mu - gt
            nees.append(float(e @ np.linalg.solve(cov, e)))
            e_t.append(e)
        nees_a = np.asarray(nees)
        inside.append(float(np.mean(nees_a <= CHI2_2_95)) if len(nees_a) else 0.0)
        mean_nees.append(float(nees_a.mean()) if len(nees_a) else float("nan"))
        errs.append(np.asarray(e_t).reshape(-1, 2))
    best = int(np.argmin(np.abs(np.asarray(inside) - 0.95))) if wins_all else 0
    rmse = float(np.sqrt(np.mean(np.sum(errs[best] ** 2, axis=1)))) if len(errs[best]) else float("nan")
    return CalibrationResult(float(temperatures[best]), list(temperatures), inside, mean_nees, len(idx), len(wins_all), rmse)
