"""Coarse recall@k: the share of queries with the ground truth in one of the k best-scored cells.

The local crop around the ground truth is cut into cells; a query is a hit at k when one of its k
best-scored cells *contains* the ground truth, where "contains" means the ground-truth position
lies inside the cell's square footprint of side ``cell_size`` centred at the cell centre,
half-open: ``-s/2 <= gt - centre < s/2`` on each axis (``in_cell``), so a position on a shared
edge belongs to exactly one cell when cells tile without gaps. Queries whose ground truth lies in
no candidate cell (outside the crop) are counted separately as ``uncovered``, never as hits.

Validation during training reports it, and so does the evaluation (``bevloc.eval.metrics``
re-exports these names with the paper's other metrics); it needs numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ShapeError

__all__ = ["RecallResult", "in_cell", "coarse_hits", "recall_at_k"]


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
