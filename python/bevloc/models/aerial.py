"""Aerial encoders: AeroBEV (coarse, map-aligned cells) and AeroBEVFine (robot-aligned chips).

Both are the same architecture — image backbone -> spatial embedding head — and differ only in the
loss they are trained with (paper §III-C). Inputs are chips in the BEV layout of ``rust/src/lib.rs``
(axis 1 = the chip frame's +x, axis 2 = +y), as ``bevloc.maps`` cuts them, channels first.
"""

from __future__ import annotations

import torch
from torch import nn

from ..errors import ShapeError
from .backbones import build_backbone
from .config import AerialConfig
from .heads import EmbeddingHead

__all__ = ["AerialConfig", "AerialEncoder"]


class AerialEncoder(nn.Module):
    """chips [N x 3 x S x S] RGB in [0, 1] -> embeddings [N x D] (L2-normalised)."""

    def __init__(self, cfg: AerialConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = build_backbone(cfg.backbone)
        self.head = EmbeddingHead(cfg.backbone.out_channels, cfg.embedding_dim, cfg.head_grid)

    def forward(self, chips: torch.Tensor) -> torch.Tensor:
        if chips.ndim != 4 or chips.shape[1] != 3:
            raise ShapeError(f"chips: expected shape (N, 3, S, S), got {tuple(chips.shape)}")
        if chips.shape[-1] != self.cfg.chip_px or chips.shape[-2] != self.cfg.chip_px:
            chips = nn.functional.interpolate(chips, size=(self.cfg.chip_px, self.cfg.chip_px), mode="bilinear", align_corners=False)
        return self.head(self.backbone(chips))
