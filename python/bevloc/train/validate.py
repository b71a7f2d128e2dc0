"""Validation: coarse recall@1..10 and the fine position error over a split, model in eval mode.

Coarse: each query window's E_G is scored against E_AC of every cell of the map-aligned crop around
the ground truth (score = E_AC . E_G, the correlation the miner uses); cells mostly off the map
(valid share < 1/2, zero-padded) are no candidates, as they are no negatives in training;
``train.recall.coarse_hits`` counts a hit at k when one of the k best cells contains the ground truth.

Fine (the paper's fine error): fine chips at the true heading are cut on a square grid of offsets
(``fine_half_width_m`` either side of the ground truth, every ``fine_step_m``); the estimate is the
centre of the best-scoring chip and the error is its RMSE against the ground truth, in metres. The
grid contains the zero offset, so a perfect fine encoder scores 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..errors import ConfigError
from ..models.model import BEVLocModel
from ..trajectory import fine_rmse
from .recall import coarse_hits, recall_at_k
from .samples import TrainSamples, batch_to, collate

__all__ = ["ValidationConfig", "validate", "evaluate_queries", "query_indices"]


@dataclass(frozen=True)
class ValidationConfig:
    """What a validation pass evaluates."""

    max_queries: int = 200  #: windows evaluated, spread evenly over the split
    fine_half_width_m: float = 3.0  #: offset grid reaches this far from the GT (tau_d), m
    fine_step_m: float = 0.75  #: offset grid spacing, m
    batch_size: int = 4  #: windows per forward pass

    def __post_init__(self) -> None:
        if self.max_queries < 1 or self.batch_size < 1:
            raise ConfigError(f"ValidationConfig: max_queries and batch_size must be >= 1, got {self.max_queries}, {self.batch_size}")
        if not (self.fine_step_m > 0 and self.fine_half_width_m >= 0):
            raise ConfigError(f"ValidationConfig: need fine_step_m > 0 and fine_half_width_m >= 0, got {self.fine_step_m}, {self.fine_half_width_m}")


def query_indices(n: int, max_queries: int) -> np.ndarray:
    """At most ``max_queries`` window indices spread evenly over ``n`` (all when fewer)."""
    if n <= max_queries:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_queries).round().astype(np.int64))


def _offset_grid(cfg: ValidationConfig) -> np.ndarray:
    k = int(np.floor(cfg.fine_half_width_m / cfg.fine_step_m + 1e-9))
    a = np.arange(-k, k + 1) * cfg.fine_step_m
    gx, gy = np.meshgrid(a, a, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


@torch.no_grad()
def validate(model: BEVLocModel, samples: TrainSamples, cfg: ValidationConfig = ValidationConfig(), device: str = "cpu") -> dict[str, float]:
    """``{"recall@1", ..., "recall@10", "fine_rmse_m", "queries", "uncovered"}`` over ``samples``
    (a split): the whole recall@k curve for k = 1..10 as flat float entries. Restores the
    model's train/eval mode afterwards."""
    hits, est, gts = evaluate_queries(model, samples, cfg, device)
    rec = recall_at_k(hits, 10)
    return {
        **{f"recall@{k}": rec.recall[k] for k in range(1, 11)},
        "fine_rmse_m": fine_rmse(est, gts),
        "queries": float(rec.queries), "uncovered": float(rec.uncovered),
    }


@torch.no_grad()
def evaluate_queries(
    model: BEVLocModel, samples: TrainSamples, cfg: ValidationConfig = ValidationConfig(), device: str = "cpu"
) -> tuple[list[np.ndarray | None], np.ndarray, np.ndarray]:
    """Per query window (``query_indices`` of ``samples``): the ``coarse_hits`` result (k = 1..10,
    None when no candidate cell contains the ground truth), and the fine estimate and ground
    truth (each [Q x 2], m, map CRS). Restores the model's train/eval mode afterwards."""
    was_training = model.training
    model.eval()
    grid = _offset_grid(cfg)
    hits, est, gts = [], [], []
    idx = query_indices(len(samples), cfg.max_queries)
    try:
        for start in range(0, len(idx), cfg.batch_size):
            items = [samples[int(k)] for k in idx[start : start + cfg.batch_size]]
            batch = batch_to(collate(items), device)
            n, b = batch["images"].shape[:2]
            T = batch["T_base_cam"][:, None].expand(n, b, 4, 4) if batch["T_base_cam"].ndim == 3 else batch["T_base_cam"]
            e_g, e_c, _ = model((batch["images"], batch["depth"], batch["K"], T, batch["odom"]), batch["cells"].flatten(0, 1), None)
            e_c = e_c.reshape(n, -1, e_g.shape[1])
            scores = torch.einsum("nmd,nd->nm", e_c, e_g).cpu().numpy()
            on_map = batch["cells_valid"].flatten(2).float().mean(dim=2).cpu().numpy() >= 0.5
            scores[~on_map] = -np.inf  # cells mostly off the map are never candidates
            for i, item in enumerate(items):
                gt = item["gt"][-1].numpy()
                hits.append(coarse_hits(scores[i], item["cell_centers"].numpy(), float(item["cell_size_m"]), gt[:2]))
                centers = gt[None, :2] + grid
                amap = samples.map_of(int(idx[start + i]))  # a pooled multi-place split: the sample's own map
                chips = samples.chips(centers, np.full(len(grid), gt[2]), amap).to(device)
                _, _, e_f = model(None, None, chips)
                best = int(torch.argmax(e_f @ e_g[i]))
                est.append(centers[best])
                gts.append(gt[:2])
    finally:
        model.train(was_training)
    return hits, np.asarray(est, dtype=np.float64).reshape(-1, 2), np.asarray(gts, dtype=np.float64).reshape(-1, 2)
