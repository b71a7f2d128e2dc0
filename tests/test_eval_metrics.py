"""Metrics on hand-made inputs."""

import math

import numpy as np
import pytest

from bevloc.eval import metrics as M


def test_coarse_hits_rank_of_containing_cell():
    centers = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    scores = np.array([0.9, 0.1, 0.5, 0.7])
    gt = np.array([9.0, 11.0])  # inside the cell centred at (10, 10), ranked 2nd
    hits = M.coarse_hits(scores, centers, 10.0, gt, k_max=4)
    assert hits.tolist() == [False, True, True, True]


def test_ground_truth_outside_every_cell_is_uncovered():
    centers = np.array([[0.0, 0.0]])
    assert M.coarse_hits(np.array([1.0]), centers, 10.0, np.array([5.0, 0.0])) is None  # on the edge: half-open
    res = M.recall_at_k([None, np.array([True, True]), np.array([False, True])], k_max=2)
    assert res.uncovered == 1 and res.queries == 3
    assert res.recall == {1: 0.5, 2: 1.0}


def test_fine_rmse_is_a_root_mean_square():
    est = np.array([[3.0, 4.0], [0.0, 0.0]])
    gt = np.zeros((2, 2))
    assert M.fine_rmse(est, gt) == pytest.approx(math.sqrt((25 + 0) / 2))


def test_nees_of_consistent_gaussian_samples():
    rng = np.random.default_rng(0)
    n = 4000
    cov = np.array([[4.0, 1.0], [1.0, 1.0]])
    e = rng.multivariate_normal([0, 0], cov, n)
    s = M.nees_summary(M.nees(e, np.broadcast_to(cov, (n, 2, 2)), np.zeros((n, 2))))
    assert s.mean == pytest.approx(2.0, abs=0.1)
    assert s.inside_95 == pytest.approx(0.95, abs=0.01)


def test_trajectory_errors_with_evo():
    t = np.arange(0, 60, 0.1)
    gt = np.column_stack([2.0 * t, np.zeros_like(t), np.zeros_like(t)])  # 120 m straight line
    est = gt.copy()
    est[:, 1] += 3.0  # constant 3 m lateral offset
    out = M.trajectory_errors(t, est, t, gt)
    assert out["ape_rmse"] == pytest.approx(3.0, abs=1e-6)
    assert out["rpe_10m_rmse"] == pytest.approx(0.0, abs=1e-6)  # a constant offset has no relative error
    assert out["matched_poses"] == len(t)
    assert math.isnan(out["rpe_1000m_rmse"]) if "rpe_1000m_rmse" in out else True
