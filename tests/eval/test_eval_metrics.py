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


def test_nees_on_the_observed_axis_keeps_the_chi2_2_scale():
    """One axis marked unobserved (50 m std-dev): the error along it is ignored, the observed one is
    scored as chi2(1) and mapped to chi2(2) by quantile, checked against scipy's chi2."""
    chi2 = pytest.importorskip("scipy.stats").chi2
    rng = np.random.default_rng(1)
    n = 4000
    c, s = math.cos(0.6), math.sin(0.6)
    vec = np.array([[c, -s], [s, c]])  # columns: the observed axis (1.5 m) and the unobserved one
    cov = vec @ np.diag([1.5**2, 50.0**2]) @ vec.T
    e = rng.normal(0, 1.5, n)[:, None] * vec[:, 0] + rng.normal(0, 8.0, n)[:, None] * vec[:, 1]  # 8 m along: not 50
    v = M.nees_observed(e, np.broadcast_to(cov, (n, 2, 2)), np.zeros((n, 2)), np.ones(n, dtype=int))
    ref = chi2.ppf(chi2.cdf((e @ vec[:, 0]) ** 2 / 1.5**2, 1), 2)
    finite = np.isfinite(ref)
    np.testing.assert_allclose(v[finite], ref[finite], rtol=1e-6)
    summary = M.nees_summary(v)
    assert summary.mean == pytest.approx(2.0, abs=0.1) and summary.inside_95 == pytest.approx(0.95, abs=0.01)
    plain = M.nees_summary(M.nees(e, np.broadcast_to(cov, (n, 2, 2)), np.zeros((n, 2))))
    assert plain.mean < 1.2  # what the unobserved axis did to the plain NEES


def test_nees_observed_mixes_full_and_one_axis_registrations_and_is_smooth_in_the_tail():
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]], [[2500.0, 0.0], [0.0, 1.0]], [[2500.0, 0.0], [0.0, 2500.0]]])
    e = np.array([[2.0, 1.0], [30.0, 2.0], [1.0, 1.0]])
    v = M.nees_observed(e, cov, np.zeros((3, 2)), np.array([0, 1, 2]))
    assert v[0] == pytest.approx(1.0 + 1.0)
    assert v[1] == pytest.approx(-2.0 * math.log(math.erfc(math.sqrt(4.0 / 2.0))))
    assert np.isnan(v[2])
    # the asymptote takes over at z = 25 (x = 1250) without a jump
    lo, hi = (M.nees_observed(np.array([[0.0, math.sqrt(x)]]), cov[1:2], np.zeros((1, 2)), np.array([1]))[0] for x in (1249.999, 1250.001))
    assert hi - lo == pytest.approx(0.002, rel=2e-2)  # the slope there is 1 + O(1/x)
    chi2 = pytest.importorskip("scipy.stats").chi2
    for x in (900.0, 1300.0, 1380.0):  # the asymptote against scipy's tail (sf, isf) while sf is representable
        got = M.nees_observed(np.array([[0.0, math.sqrt(x)]]), cov[1:2], np.zeros((1, 2)), np.array([1]))[0]
        assert got == pytest.approx(chi2.isf(chi2.sf(x, 1), 2), rel=1e-9)
    with pytest.raises(M.ShapeError):
        M.nees_observed(e, cov, np.zeros((3, 2)), np.array([0, 1]))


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
