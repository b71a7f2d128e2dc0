"""The paper's metrics (and covariance consistency), as plain functions.

* Coarse recall@k (defined in ``bevloc.train.recall``, which validation shares): a query is a hit
  at k when one of its k best-scored cells of the crop around the ground truth contains the
  ground truth (``in_cell``: half-open squares); queries whose ground truth lies in no candidate
  cell are counted as ``uncovered``, never as hits.
* Fine match error (``bevloc.trajectory.fine_rmse``): a real root-mean-square of the 2-D position
  error, in metres.
* Trajectory error (``bevloc.trajectory.trajectory_errors``): APE RMSE and RPE over fixed
  travelled distances with the ``evo`` library.
* NEES: ``e^T Sigma^-1 e`` for 2-D registrations — mean 2 and 95 % inside chi2(2).ppf(0.95)
  = 5.991 for a consistent estimator. A registration whose matcher marked an axis *unobserved*
  (given a deliberately huge variance so that the fusion ignores it) is scored on its observed
  axis alone: its 1-dof NEES ``(v^T e)^2 / lambda`` is mapped to the chi2(2) value of the same
  quantile, ``-2 ln erfc(sqrt(x / 2))`` (``nees_observed``), so one pooled set keeps the 2-dof
  scale (mean 2, 95 % inside 5.991) and is not diluted by the huge variance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ShapeError
from ..train.recall import RecallResult, coarse_hits, in_cell, recall_at_k
from ..trajectory import fine_rmse, trajectory_errors

__all__ = [
    "RecallResult",
    "in_cell",
    "coarse_hits",
    "recall_at_k",
    "fine_rmse",
    "nees",
    "nees_observed",
    "NeesSummary",
    "nees_summary",
    "trajectory_errors",
]

CHI2_2DOF_95 = 5.991464547107979


def nees(est_xy: np.ndarray, cov: np.ndarray, gt_xy: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared per registration: [N] from est [N x 2], cov [N x 2 x 2]."""
    e = np.asarray(est_xy, dtype=np.float64) - np.asarray(gt_xy, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    if cov.shape != (len(e), 2, 2):
        raise ShapeError(f"cov: expected shape ({len(e)}, 2, 2), got {cov.shape}")
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov), e)


def _chi2_1dof_as_2dof(x: float) -> float:
    """The chi2(2) quantile of chi2(1)'s CDF at x: ``-2 ln erfc(z)``, z = sqrt(x / 2); past z = 25
    (erfc nears underflow) from erfc's asymptotic series
    ``e^(-z^2) / (z sqrt(pi)) (1 - 1/(2z^2) + 3/(4z^4) - 15/(8z^6))``, relative error < 1e-10."""
    z = math.sqrt(max(x, 0.0) / 2.0)
    if z < 25.0:
        return -2.0 * math.log(math.erfc(z))
    w = 1.0 / (z * z)
    return 2.0 * (z * z + math.log(z * math.sqrt(math.pi)) - math.log1p(-0.5 * w + 0.75 * w * w - 1.875 * w**3))


def nees_observed(est_xy: np.ndarray, cov: np.ndarray, gt_xy: np.ndarray, unobserved: np.ndarray) -> np.ndarray:
    """NEES on the observed axes, on the chi2(2) scale (module docstring): [N].

    ``unobserved`` [N] int: 0 = both axes observed (plain ``nees``), 1 = the covariance's largest
    eigen-axis is unobserved (scored along the other), 2 = nothing observed (NaN)."""
    e = np.asarray(est_xy, dtype=np.float64) - np.asarray(gt_xy, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    u = np.asarray(unobserved, dtype=np.int64)
    if cov.shape != (len(e), 2, 2) or u.shape != (len(e),):
        raise ShapeError(f"cov, unobserved: expected shapes ({len(e)}, 2, 2), ({len(e)},), got {cov.shape}, {u.shape}")
    out = np.full(len(e), np.nan)
    full = u == 0
    if full.any():
        out[full] = nees(e[full], cov[full], np.zeros_like(e[full]))
    one = u == 1
    if one.any():
        lam, vec = np.linalg.eigh(cov[one])  # ascending per registration: the observed axis is the smaller one
        x = np.einsum("ni,ni->n", vec[:, :, 0], e[one]) ** 2 / lam[:, 0]
        out[one] = [_chi2_1dof_as_2dof(float(v)) for v in x]
    return out


@dataclass(frozen=True)
class NeesSummary:
    mean: float  #: 2 for a consistent 2-D estimator
    inside_95: float  #: share with NEES <= chi2(2).ppf(0.95); 0.95 when consistent
    count: int


def nees_summary(values: np.ndarray) -> NeesSummary:
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return NeesSummary(float("nan"), float("nan"), 0)
    return NeesSummary(float(v.mean()), float(np.mean(v <= CHI2_2DOF_95)), int(len(v)))
