"""The paper's hard-negative miners (BEVLoc §III-D).

Coarse: among the non-intersecting cells of the local crop, the single positive is the cell whose
centre is closest to the robot; negatives are every other cell whose correlation with the ground
embedding is >= 0, plus the top 25 % of the false-positive correlations — so at least 25 % of the
cells (rounded up, never the positive) are always negatives.

Fine: chip offsets sampled uniformly over the disk of radius sqrt(2) tau_d around the true position
in a random direction. The paper writes the offset as ``U[0, sqrt(2) tau_d]`` and wants a positive
and a negative "equally likely": a radius ``sqrt(2) tau_d sqrt(u)`` (area-uniform) gives exactly
P(||o|| < tau_d) = 1/2, which a radius uniform in [0, sqrt(2) tau_d] would not (0.71). Rotation
negatives are chips at the true position rotated by sampled angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .errors import ConfigError, ShapeError

__all__ = ["MiningConfig", "coarse_positive", "mine_coarse_negatives", "sample_far_offsets", "sample_offsets", "sample_rotations"]


@dataclass(frozen=True)
class MiningConfig:
    """Miner settings (the paper's values as defaults)."""

    top_false_positive_fraction: float = 0.25  #: share of cells always mined as negatives
    tau_d_m: float = 3.0  #: fine positive radius tau_d, m (= tau_far)
    n_offsets: int = 16  #: offset chips per sample
    n_rot: int = 8  #: rotated chips per sample (n_rot)
    max_rot_deg: float = 180.0  #: rotations sampled in [-max, max]
    #: the coarse crop is centred at the ground truth plus an offset uniform in +-this share of a
    #: cell per axis (0.5: the robot anywhere in its cell, as at inference; 0: always centred)
    crop_jitter: float = 0.5
    #: extra offset chips per sample (beyond the paper), all negatives, area-uniform in the annulus
    #: sqrt(2) tau_d .. far_radius_m: the paper's offsets stay within sqrt(2) tau_d (4.2 m), so
    #: nothing teaches the fine network that a chip 5-9 m along the trail is wrong, and its volume
    #: is flat across a tracking window (+-8 m)
    far_offsets: int = 0
    far_radius_m: float = 9.0

    def __post_init__(self) -> None:
        if self.far_offsets < 0 or (self.far_offsets and not self.far_radius_m > math.sqrt(2.0) * self.tau_d_m):
            raise ConfigError(f"MiningConfig: far_offsets >= 0 and far_radius_m > sqrt(2) tau_d, got {self.far_offsets}, {self.far_radius_m}")


def coarse_positive(cell_centers: np.ndarray, robot_xy: np.ndarray) -> int:
    """Index of the cell whose centre [N x 2] (m) is closest to the robot position [2] (m)."""
    c = np.asarray(cell_centers, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or len(c) == 0:
        raise ShapeError(f"cell_centers: expected shape (N >= 1, 2), got {c.shape}")
    return int(np.argmin(np.linalg.norm(c - np.asarray(robot_xy, dtype=np.float64)[None], axis=1)))


def mine_coarse_negatives(corr: torch.Tensor, positive: int, top_fraction: float = 0.25) -> torch.Tensor:
    """Negative mask [N] for correlations corr [N] = E_G . E_AC (detached inside).

    negatives = {i != positive : corr_i >= 0} ∪ {the ceil(top_fraction * N) non-positive cells with
    the highest correlation}.
    """
    if corr.ndim != 1:
        raise ShapeError(f"corr: expected shape (N,), got {tuple(corr.shape)}")
    n = corr.shape[0]
    c = corr.detach().clone()
    neg = c >= 0
    neg[positive] = False
    k = min(n - 1, math.ceil(top_fraction * n))
    if k > 0:
        c[positive] = -math.inf
        neg[torch.topk(c, k).indices] = True
    return neg


def sample_offsets(n: int, tau_d: float, generator: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n offsets (m) [n x 2] area-uniform in the disk of radius sqrt(2) tau_d, and their labels
    ``||o|| < tau_d`` [n] bool."""
    r = math.sqrt(2.0) * tau_d * np.sqrt(generator.uniform(0.0, 1.0, n))
    phi = generator.uniform(-math.pi, math.pi, n)
    off = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    return off, r < tau_d


def sample_far_offsets(n: int, r_in: float, r_out: float, generator: np.random.Generator) -> np.ndarray:
    """n offsets (m) [n x 2] area-uniform in the annulus r_in <= ||o|| < r_out."""
    r = np.sqrt(generator.uniform(r_in**2, r_out**2, n))
    phi = generator.uniform(-math.pi, math.pi, n)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)


def sample_rotations(n_rot: int, max_deg: float, generator: np.random.Generator) -> np.ndarray:
    """n_rot rotation offsets (rad) uniform in [-max_deg, max_deg] degrees."""
    return np.deg2rad(generator.uniform(-max_deg, max_deg, n_rot))
