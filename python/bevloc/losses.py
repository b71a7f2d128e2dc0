"""The paper's contrastive losses (BEVLoc §III-D), on L2-normalised embeddings.

Distance. For unit vectors ``a, b`` we use the Euclidean (chordal) distance
``d(a, b) = ||a - b|| = sqrt(2 (1 - a.b))`` in [0, 2], as the paper's public code did. The margins
(``m_c = 1.5``, ``m_o = 1.5``, ``m_R = 0.8``, ``m_B = 1.25``) are distances on that scale.

General terms (paper eq. L+ and L-), over a set of aerial embeddings with labels ``y`` (1 positive,
0 negative) and optional per-sample weights ``w``::

    L+ = sum_i w_i y_i d_i / sum_i y_i
    L- = sum_i w_i (1 - y_i) max(0, m - d_i) / sum_i (1 - y_i)

An empty positive (or negative) set contributes 0. The hinge ``max(0, .)`` keeps negatives that
are already farther than the margin from pulling the loss negative (the paper writes ``m - d``;
with ``d <= 2 < m + 2`` the hinge only differs once a negative is beyond the margin).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .errors import ShapeError
from .types import wrap_angle

__all__ = [
    "LossConfig",
    "embedding_distance",
    "contrastive_terms",
    "coarse_loss",
    "gaussian_weight",
    "offset_loss",
    "rotation_labels",
    "rotation_loss",
    "within_batch_labels",
    "within_batch_loss",
]


@dataclass(frozen=True)
class LossConfig:
    """Margins and thresholds of the paper's losses (its values as defaults)."""

    m_coarse: float = 1.5  #: coarse negative margin m_c
    m_offset: float = 1.5  #: fine offset negative margin m_o
    sigma_offset_px: float = 64.0  #: Gaussian width sigma_o of the offset loss, map pixels
    m_rotation: float = 0.8  #: rotation negative margin m_R
    tau_rotation_deg: float = 10.0  #: chips rotated more than this are rotation negatives
    m_batch: float = 1.25  #: within-batch negative margin m_B
    tau_far_m: float = 3.0  #: within-batch positive radius tau_far, m


def embedding_distance(e_g: torch.Tensor, e_a: torch.Tensor) -> torch.Tensor:
    """Chordal distance between unit embeddings.

    e_g: [D] or [N x D]; e_a: [N x D] -> [N]. Inputs are assumed L2-normalised; the cosine is
    clamped to [-1, 1] and a tiny epsilon keeps the gradient of sqrt finite at d = 0.
    """
    if e_a.ndim != 2:
        raise ShapeError(f"e_a: expected shape (N, D), got {tuple(e_a.shape)}")
    cos = (e_a * e_g).sum(dim=-1).clamp(-1.0, 1.0)
    return torch.sqrt(torch.clamp(2.0 * (1.0 - cos), min=0.0) + 1e-12)


def contrastive_terms(
    d: torch.Tensor, y: torch.Tensor, margin: float, weight: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """(L+, L-) for distances d [N], labels y [N] in {0, 1}, optional weights [N]."""
    if d.shape != y.shape:
        raise ShapeError(f"y: expected shape {tuple(d.shape)} (as d), got {tuple(y.shape)}")
    y = y.to(d.dtype)
    w = torch.ones_like(d) if weight is None else weight.to(d.dtype)
    n_pos = y.sum()
    n_neg = (1.0 - y).sum()
    pos = (w * y * d).sum() / n_pos.clamp(min=1.0)
    neg = (w * (1.0 - y) * torch.clamp(margin - d, min=0.0)).sum() / n_neg.clamp(min=1.0)
    return pos, neg


def coarse_loss(
    e_g: torch.Tensor, e_cells: torch.Tensor, positive: int, negatives: torch.Tensor, cfg: LossConfig = LossConfig()
) -> torch.Tensor:
    """Coarse loss L_c = L+ + L-(m_c) over the mined cells.

    e_g: [D] ground embedding; e_cells: [N x D] cell embeddings; positive: index of the cell closest
    to the robot; negatives: [N] bool mask from ``mining.mine_coarse_negatives``. Cells that are
    neither the positive nor mined negatives do not contribute.
    """
    d = embedding_distance(e_g, e_cells)
    keep = negatives.clone()
    keep[positive] = True
    y = torch.zeros_like(d)
    y[positive] = 1.0
    pos, neg = contrastive_terms(d[keep], y[keep], cfg.m_coarse)
    return pos + neg


def gaussian_weight(d: torch.Tensor, sigma: float) -> torch.Tensor:
    """G(d, sigma) = exp(-0.5 (d / sigma)^2)."""
    return torch.exp(-0.5 * (d / sigma) ** 2)


def offset_loss(
    e_g: torch.Tensor, e_chips: torch.Tensor, y: torch.Tensor, dist_px: torch.Tensor, cfg: LossConfig = LossConfig()
) -> torch.Tensor:
    """Fine offset loss L_O = G(d_p, sigma_o) L(y_o, m_o).

    e_g: [D]; e_chips: [N x D] embeddings of chips at sampled offsets; y: [N] offset labels
    (``||offset|| < tau_d``); dist_px: [N] physical offset of each chip from the ground truth in map
    pixels. Each sample's term is weighted by G(d_p, sigma_o).
    """
    d = embedding_distance(e_g, e_chips)
    pos, neg = contrastive_terms(d, y, cfg.m_offset, weight=gaussian_weight(dist_px.to(d.dtype), cfg.sigma_offset_px))
    return pos + neg


def rotation_labels(delta_yaw: torch.Tensor, tau_deg: float = 10.0) -> torch.Tensor:
    """1 where a chip's rotation from the true heading is within tau (wrap-around handled)."""
    wrapped = torch.as_tensor(wrap_angle(delta_yaw.detach().cpu().double().numpy()), dtype=torch.float64)
    return (wrapped.abs() <= torch.deg2rad(torch.tensor(tau_deg, dtype=torch.float64))).to(delta_yaw.device).float()


def rotation_loss(
    e_g: torch.Tensor, e_rot: torch.Tensor, delta_yaw: torch.Tensor, cfg: LossConfig = LossConfig()
) -> torch.Tensor:
    """Rotation loss L_R = L(y_R, m_R): chips at the true position rotated by delta_yaw [N] rad."""
    d = embedding_distance(e_g, e_rot)
    pos, neg = contrastive_terms(d, rotation_labels(delta_yaw, cfg.tau_rotation_deg).to(d.dtype), cfg.m_rotation)
    return pos + neg


def within_batch_labels(positions: torch.Tensor, ref: int = -1, tau_far: float = 3.0) -> torch.Tensor:
    """y_B[i] = ||p_i - p_ref|| <= tau_far for positions [B x 2] metres; ref defaults to the last."""
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ShapeError(f"positions: expected shape (B, 2), got {tuple(positions.shape)}")
    return (torch.linalg.norm(positions - positions[ref], dim=1) <= tau_far).float()


def within_batch_loss(
    e_g_ref: torch.Tensor, e_a_batch: torch.Tensor, positions: torch.Tensor, ref: int = -1, cfg: LossConfig = LossConfig()
) -> torch.Tensor:
    """Within-batch loss L_B = L(y_B, m_B).

    e_g_ref: [D] ground embedding of the reference (last) pose; e_a_batch: [B x D] aerial
    embeddings at each batch element's true pose; positions: [B x 2] true positions (m). Row i of
    ``e_a_batch`` is labelled by row i of ``positions`` (the alignment the public code got wrong).
    """
    if e_a_batch.shape[0] != positions.shape[0]:
        raise ShapeError(f"positions: expected {e_a_batch.shape[0]} rows (one per embedding), got {positions.shape[0]}")
    d = embedding_distance(e_g_ref, e_a_batch)
    y = within_batch_labels(positions, ref, cfg.tau_far_m).to(d.dtype)
    pos, neg = contrastive_terms(d, y, cfg.m_batch)
    return pos + neg
