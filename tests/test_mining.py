"""The paper's miners on hand-made inputs."""

import math

import numpy as np
import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module

from bevloc import mining
from bevloc.errors import ConfigError, ShapeError


def test_coarse_positive_is_closest_cell():
    centers = np.array([[0.0, 0.0], [9.6, 0.0], [0.0, 9.6], [9.6, 9.6]])
    assert mining.coarse_positive(centers, np.array([7.0, 8.0])) == 3
    assert mining.coarse_positive(centers, np.array([1.0, 6.0])) == 2
    with pytest.raises(ShapeError):
        mining.coarse_positive(np.zeros((0, 2)), np.zeros(2))


def test_negatives_are_nonnegative_correlations_plus_top_quarter():
    corr = torch.tensor([0.9, 0.2, -0.1, -0.5, -0.7, -0.2, -0.3, -0.9])
    neg = mining.mine_coarse_negatives(corr, positive=0)
    # corr >= 0 (not the positive): {1}; top 25 % = 2 highest non-positive: {1, 2}
    assert neg.tolist() == [False, True, True, False, False, False, False, False]


def test_always_at_least_a_quarter_negatives():
    corr = -torch.rand(13) - 0.01  # every correlation negative
    neg = mining.mine_coarse_negatives(corr, positive=5)
    assert not neg[5]
    assert int(neg.sum()) == math.ceil(0.25 * 13)
    # the mined ones are the highest correlations other than the positive
    others = [i for i in range(13) if i != 5]
    best = sorted(others, key=lambda i: -corr[i].item())[: math.ceil(0.25 * 13)]
    assert set(torch.nonzero(neg).flatten().tolist()) == set(best)


def test_positive_never_negative_even_if_correlated():
    neg = mining.mine_coarse_negatives(torch.tensor([0.5, 0.6, 0.7]), positive=1)
    assert neg.tolist() == [True, False, True]


def test_offsets_half_positive_within_radius():
    rng = np.random.default_rng(0)
    off, y = mining.sample_offsets(20000, 3.0, rng)
    r = np.linalg.norm(off, axis=1)
    assert r.max() <= math.sqrt(2) * 3.0 + 1e-9
    assert np.array_equal(y, r < 3.0)
    assert abs(y.mean() - 0.5) < 0.02
    # direction uniform: mean offset near zero
    assert np.abs(off.mean(axis=0)).max() < 0.1


def test_far_offsets_fill_the_annulus():
    rng = np.random.default_rng(0)
    off = mining.sample_far_offsets(20000, 4.0, 9.0, rng)
    r = np.linalg.norm(off, axis=1)
    assert r.min() >= 4.0 - 1e-9 and r.max() < 9.0
    # area-uniform: the share inside radius rho is (rho^2 - 4^2) / (9^2 - 4^2)
    assert abs(np.mean(r < 7.0) - (49 - 16) / (81 - 16)) < 0.015
    assert np.abs(off.mean(axis=0)).max() < 0.1
    with pytest.raises(ConfigError, match="far_radius_m"):
        mining.MiningConfig(far_offsets=4, far_radius_m=3.0)


def test_rotations_in_range():
    rot = mining.sample_rotations(1000, 180.0, np.random.default_rng(1))
    assert rot.min() >= -math.pi and rot.max() <= math.pi
