"""The BEVLoc training objective (paper §III-D) over a ``samples.collate`` batch.

For each of the N windows of a batch, with E_G the ground embedding of the window (last frame):

* coarse: E_AC of the crop's map-aligned cells; the positive is the cell closest to the robot,
  negatives are mined by ``mining.mine_coarse_negatives`` (corr >= 0 plus the top 25 %); cells
  that are mostly off the map (valid share < 1/2) are never mined as negatives;
* offset: E_AF of the offset chips, Gaussian-weighted by their offset in map pixels;
* rotation: E_AF of the rotated chips at the true position, negatives beyond 10 degrees;
* within-batch: E_AF of the chips at the ground-truth pose of *every* frame of *every* window of
  the batch, labelled by their positions (within tau_far = 3 m of this window's last pose are
  positives), so other windows of the batch supply the far negatives.

Each term is averaged over the windows; ``total`` = the TrainConfig-weighted sum. One call of the
model's ``forward`` computes all embeddings, so DDP synchronises every encoder's gradients.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..losses import LossConfig, coarse_loss, offset_loss, rotation_loss, within_batch_loss
from ..mining import MiningConfig, mine_coarse_negatives
from .config import TrainConfig
from .samples import batch_to

__all__ = ["BEVLocObjective", "embed_batch"]


def embed_batch(net: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Embeddings of a batch: ``ground`` [N x D], ``cells`` [N x M x D], ``offset`` [N x n_off x D],
    ``rotation`` [N x n_rot x D], ``within`` [N x B x D] (``net`` is a BEVLocModel or its DDP)."""
    n, b = batch["images"].shape[:2]
    T = batch["T_base_cam"]
    if T.ndim == 3:  # one extrinsic per window -> one per frame
        T = T[:, None].expand(n, b, 4, 4)
    cells = batch["cells"]
    m = cells.shape[1]
    parts = [batch["offset_chips"], batch["rot_chips"], batch["batch_chips"]]
    sizes = [p.shape[1] for p in parts]
    fine = torch.cat(parts, dim=1).flatten(0, 1)
    e_g, e_c, e_f = net((batch["images"], batch["depth"], batch["K"], T, batch["odom"]), cells.flatten(0, 1), fine)
    e_f = e_f.reshape(n, sum(sizes), -1)
    off, rot, within = torch.split(e_f, sizes, dim=1)
    return {"ground": e_g, "cells": e_c.reshape(n, m, -1), "offset": off, "rotation": rot, "within": within}


@dataclass
class BEVLocObjective:
    """``objective(net, batch) -> {"coarse", "offset", "rotation", "batch", "total"}`` (scalars)."""

    cfg: TrainConfig  #: loss weights and the device
    losses: LossConfig = field(default_factory=LossConfig)  #: margins (the paper's)
    mining: MiningConfig = field(default_factory=MiningConfig)  #: coarse miner share

    def __call__(self, net: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        batch = batch_to(batch, self.cfg.device)
        e = embed_batch(net, batch)
        n = e["ground"].shape[0]
        cells_ok = batch["cells_valid"].flatten(2).float().mean(dim=2) >= 0.5
        within_e = e["within"].flatten(0, 1)
        within_xy = batch["batch_xy"].flatten(0, 1).double()  # map CRS metres: float64, relative per ref
        b = batch["batch_xy"].shape[1]
        terms: dict[str, list[torch.Tensor]] = {"coarse": [], "offset": [], "rotation": [], "batch": []}
        for i in range(n):
            e_g = e["ground"][i]
            pos = int(batch["positive_cell"][i])
            neg = mine_coarse_negatives(e["cells"][i] @ e_g, pos, self.mining.top_false_positive_fraction) & cells_ok[i]
            terms["coarse"].append(coarse_loss(e_g, e["cells"][i], pos, neg, self.losses))
            terms["offset"].append(offset_loss(e_g, e["offset"][i], batch["offset_labels"][i], batch["offset_dist_px"][i], self.losses))
            terms["rotation"].append(rotation_loss(e_g, e["rotation"][i], batch["rot_delta"][i], self.losses))
            ref = i * b + b - 1  # this window's last frame among all the batch's frames
            terms["batch"].append(within_batch_loss(e_g, within_e, within_xy - within_xy[ref], ref, self.losses))
        out = {k: torch.stack(v).mean() for k, v in terms.items()}
        c = self.cfg
        out["total"] = c.w_coarse * out["coarse"] + c.w_offset * out["offset"] + c.w_rotation * out["rotation"] + c.w_batch * out["batch"]
        return out
