"""The paper's losses on tiny hand-made inputs, against values worked out here."""

import math

import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module

from bevloc import losses
from bevloc.errors import ShapeError


def unit(*v):
    t = torch.tensor(v, dtype=torch.float64)
    return t / t.norm()


def test_distance_is_chordal():
    a = unit(1, 0)
    b = torch.stack([unit(1, 0), unit(0, 1), unit(-1, 0)])
    d = losses.embedding_distance(a, b)
    # sqrt(2 (1 - cos)): cos = 1, 0, -1  ->  0, sqrt(2), 2
    assert torch.allclose(d, torch.tensor([0.0, math.sqrt(2), 2.0], dtype=torch.float64), atol=1e-5)


def test_contrastive_terms_by_hand():
    d = torch.tensor([0.5, 1.0, 1.2, 1.8], dtype=torch.float64)
    y = torch.tensor([1, 1, 0, 0])
    pos, neg = losses.contrastive_terms(d, y, margin=1.5)
    assert pos.item() == pytest.approx((0.5 + 1.0) / 2)
    # negatives: max(0, 1.5 - 1.2) = 0.3, max(0, 1.5 - 1.8) = 0 -> mean 0.15
    assert neg.item() == pytest.approx(0.15)


def test_empty_sets_contribute_zero():
    d = torch.tensor([0.3, 0.4], dtype=torch.float64)
    pos, neg = losses.contrastive_terms(d, torch.tensor([0, 0]), margin=1.0)
    assert pos.item() == 0.0 and neg.item() == pytest.approx((0.7 + 0.6) / 2)


def test_coarse_loss_uses_only_positive_and_mined_negatives():
    e_g = unit(1, 0)
    cells = torch.stack([unit(1, 0), unit(0, 1), unit(-1, 0), unit(1, 1)])
    negatives = torch.tensor([False, True, False, True])
    loss = losses.coarse_loss(e_g, cells, positive=0, negatives=negatives)
    d1 = math.sqrt(2.0)  # cell 1: orthogonal
    d3 = math.sqrt(2 * (1 - math.cos(math.pi / 4)))  # cell 3: 45 degrees
    expected = 0.0 + ((1.5 - d1) + (1.5 - d3)) / 2
    assert loss.item() == pytest.approx(expected, abs=1e-6)


def test_gaussian_weight():
    w = losses.gaussian_weight(torch.tensor([0.0, 64.0]), 64.0)
    assert torch.allclose(w, torch.tensor([1.0, math.exp(-0.5)]))


def test_offset_loss_weights_each_sample():
    e_g = unit(1, 0)
    chips = torch.stack([unit(1, 1), unit(0, 1)])
    y = torch.tensor([1, 0])
    dist = torch.tensor([32.0, 128.0])
    d0 = math.sqrt(2 * (1 - math.cos(math.pi / 4)))
    d1 = math.sqrt(2.0)
    expected = math.exp(-0.5 * 0.25) * d0 + math.exp(-0.5 * 4.0) * (1.5 - d1)
    assert losses.offset_loss(e_g, chips, y, dist).item() == pytest.approx(expected, abs=1e-6)


def test_rotation_labels_wrap_around():
    deg = torch.tensor([0.0, 9.0, 11.0, 355.0, -355.0, 185.0, -170.0, 360.0])
    y = losses.rotation_labels(torch.deg2rad(deg))
    # 355 deg is -5 deg from the truth; -355 is +5; 360 is 0; 185 and -170 are far.
    assert y.tolist() == [1, 1, 0, 1, 1, 0, 0, 1]


def test_rotation_loss_by_hand():
    e_g = unit(1, 0)
    e_rot = torch.stack([unit(1, 0), unit(0, 1)])
    delta = torch.deg2rad(torch.tensor([358.0, 45.0]))
    # first is a positive at distance 0; second a negative at sqrt(2) > m_R = 0.8 -> 0
    assert losses.rotation_loss(e_g, e_rot, delta).item() == pytest.approx(0.0, abs=1e-5)
    e_rot2 = torch.stack([unit(0, 1), unit(1, 0.1)])
    d_pos = math.sqrt(2.0)
    d_neg = math.sqrt(2 * (1 - 1 / math.sqrt(1.01)))
    expected = d_pos + (0.8 - d_neg)
    assert losses.rotation_loss(e_g, e_rot2, delta).item() == pytest.approx(expected, abs=1e-5)


def test_within_batch_labels_align_with_rows():
    pos = torch.tensor([[0.0, 0.0], [10.0, 0.0], [2.0, 2.0], [1.0, 0.0]])
    # reference = last row (1, 0): distances 1, 9, sqrt(5)=2.24, 0
    assert losses.within_batch_labels(pos).tolist() == [1.0, 0.0, 1.0, 1.0]
    e_g = unit(1, 0)
    e_a = torch.stack([unit(1, 0), unit(1, 0), unit(0, 1), unit(1, 0)])
    # positives rows 0, 2, 3 with d = 0, sqrt(2), 0 ; negative row 1 with d = 0 -> 1.25
    expected = math.sqrt(2.0) / 3 + 1.25
    assert losses.within_batch_loss(e_g, e_a, pos).item() == pytest.approx(expected, abs=1e-5)


def test_within_batch_rejects_misaligned_labels():
    with pytest.raises(ShapeError, match="positions"):
        losses.within_batch_loss(unit(1, 0), torch.stack([unit(1, 0)] * 3), torch.zeros(4, 2))


def test_losses_are_differentiable():
    e_g = torch.nn.functional.normalize(torch.randn(8, dtype=torch.float64), dim=0).requires_grad_()
    cells = torch.nn.functional.normalize(torch.randn(5, 8, dtype=torch.float64), dim=1)
    loss = losses.coarse_loss(e_g, cells, 2, torch.ones(5, dtype=torch.bool))
    loss.backward()
    assert torch.isfinite(e_g.grad).all() and e_g.grad.abs().sum() > 0
