"""The paper's metrics (and covariance consistency), as plain functions.

* Coarse recall@k: the local crop around the ground truth is cut into cells; a query is a hit at k
  when one of its k best-scored cells *contains* the ground truth, where "contains" means the
  ground-truth position lies inside the cell's square footprint of side ``cell_size`` centred at
  the cell centre, half-open: ``-s/2 <= gt - centre < s/2`` on each axis (``in_cell``), so a
  position on a shared edge belongs to exactly one cell when cells tile without gaps. Queries
  whose ground truth lies in no candidate cell (outside the crop) are counted separately as
  ``uncovered``, never as hits.
* Fine match error: a real root-mean-square of the 2-D position error, in metres.
* Trajectory error: APE RMSE and RPE over fixed travelled distances with the ``evo`` library.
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


@dataclass(frozen=True)
class RecallResult:
    recall: dict[int, float]  #: k -> fraction of covered queries with a hit at k
    queries: int  #: all queries
    uncovered: int  #: queries whose ground truth was in no cell (not counted as hits)


def in_cell(points: np.ndarray, centers: np.ndarray, cell_size: float) -> np.ndarray:
    """[P x N] bool: point p lies in the square cell n (side ``cell_size`` m, centre ``centers[n]``),
    half-open on each axis: ``-s/2 <= p - c < s/2``. points [P x 2], centers [N x 2], metres."""
    d = np.asarray(points, dtype=np.float64)[:, None, :] - np.asarray(centers, dtype=np.float64)[None, :, :]
    h = cell_size / 2
    return np.all((d >= -h) & (d < h), axis=2)


def coarse_hits(scores: np.ndarray, cell_centers: np.ndarray, cell_size: float, gt_xy: np.ndarray, k_max: int = 10) -> np.ndarray | None:
    """For one query: hit[k-1] for k = 1..k_max, or None when no cell contains the ground truth.

    scores [N]; cell_centers [N x 2] m; cell_size m; gt_xy [2] m.
    """
    scores = np.asarray(scores, dtype=np.float64)
    c = np.asarray(cell_centers, dtype=np.float64)
    if c.ndim != 2 or c.shape != (len(scores), 2):
        raise ShapeError(f"cell_centers: expected shape ({len(scores)}, 2), got {c.shape}")
    inside = in_cell(np.asarray(gt_xy, dtype=np.float64)[None], c, cell_size)[0]
    if not inside.any():
        return None
    order = np.argsort(-scores, kind="stable")
    first = int(np.nonzero(inside[order])[0][0])  # rank of the best containing cell
    return np.arange(1, k_max + 1) > first


def recall_at_k(per_query_hits: list[np.ndarray | None], k_max: int = 10) -> RecallResult:
    """Aggregate ``coarse_hits`` results of many queries."""
    covered = [h for h in per_query_hits if h is not None]
    n = len(covered)
    rec = {k: (float(np.mean([h[k - 1] for h in covered])) if n else 0.0) for k in range(1, k_max + 1)}
    return RecallResult(recall=rec, queries=len(per_query_hits), uncovered=len(per_query_hits) - n)


def fine_rmse(est_xy: np.ndarray, gt_xy: np.ndarray) -> float:
    """sqrt(mean ||est - gt||^2) over [N x 2] positions in metres."""
    e = np.asarray(est_xy, dtype=np.float64) - np.asarray(gt_xy, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] != 2:
        raise ShapeError(f"est_xy: expected shape (N, 2), got {e.shape}")
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else float("nan")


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


def _to_evo(stamps: np.ndarray, xyyaw: np.ndarray):
    from evo.core.trajectory import PoseTrajectory3D

    p = np.asarray(xyyaw, dtype=np.float64)
    xyz = np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))])
    half = p[:, 2] / 2
    quat_wxyz = np.column_stack([np.cos(half), np.zeros(len(p)), np.zeros(len(p)), np.sin(half)])
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=quat_wxyz, timestamps=np.asarray(stamps, dtype=np.float64))


def trajectory_errors(
    stamps_est: np.ndarray, est: np.ndarray, stamps_gt: np.ndarray, gt: np.ndarray, rpe_deltas_m: tuple[float, ...] = (10.0, 100.0), max_dt: float = 0.05
) -> dict[str, float]:
    """APE RMSE (m) and RPE RMSE over each travelled distance (m), via evo.

    est/gt: [N x 3] (x, y, yaw) in the world frame; trajectories are associated by stamp (nearest
    within ``max_dt`` s); no alignment is applied — the estimate is already in the map frame.
    RPE for a distance longer than the trajectory is NaN.
    """
    from evo.core import metrics, sync
    from evo.core.units import Unit

    t_gt, t_est = sync.associate_trajectories(_to_evo(stamps_gt, gt), _to_evo(stamps_est, est), max_diff=max_dt)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((t_gt, t_est))
    out = {"ape_rmse": float(ape.get_statistic(metrics.StatisticsType.rmse)), "matched_poses": int(t_gt.num_poses)}
    for d in rpe_deltas_m:
        rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=d, delta_unit=Unit.meters, all_pairs=True)
        try:
            rpe.process_data((t_gt, t_est))
            out[f"rpe_{d:g}m_rmse"] = float(rpe.get_statistic(metrics.StatisticsType.rmse))
        except Exception:  # noqa: BLE001 - evo raises when no pair spans the distance
            out[f"rpe_{d:g}m_rmse"] = float("nan")
    return out
