"""Shared heads: the BEV encoder trunk with an up-path, and the spatial embedding head."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .backbones import BasicBlock

__all__ = ["BevEncoder", "EmbeddingHead"]


class EmbeddingHead(nn.Module):
    """Feature map [N x C x h x w] -> L2-normalised embedding [N x D].

    The map is average-pooled to ``grid x grid`` cells and flattened before the linear layer, so the
    embedding keeps the spatial layout (and hence translation and rotation) of its input — what the
    fine matching needs; a global pool would make it rotation-invariant.
    """

    def __init__(self, channels: int, dim: int, grid: int = 4) -> None:
        super().__init__()
        self.grid = grid
        self.linear = nn.Linear(channels * grid * grid, dim)

    def forward(self, fmap: torch.Tensor) -> torch.Tensor:
        pooled = F.adaptive_avg_pool2d(fmap, self.grid).flatten(1)
        return F.normalize(self.linear(pooled), dim=1)


class BevEncoder(nn.Module):
    """ResNet-style BEV trunk (1/2, 1/4, 1/8) with an up-path back to 1/2 (as in LSS/SimpleBEV).

    [N x C_in x X x Y] -> [N x C_out x X/2 x Y/2].
    """

    def __init__(self, c_in: int, width: int = 64, c_out: int = 128) -> None:
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(c_in, width, 3, 2, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True))
        self.layer1 = nn.Sequential(BasicBlock(width, width), BasicBlock(width, width))  # 1/2
        self.layer2 = nn.Sequential(BasicBlock(width, 2 * width, 2), BasicBlock(2 * width, 2 * width))  # 1/4
        self.layer3 = nn.Sequential(BasicBlock(2 * width, 4 * width, 2), BasicBlock(4 * width, 4 * width))  # 1/8
        self.up = nn.Sequential(
            nn.Conv2d(4 * width + width, c_out, 3, 1, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1 = self.layer1(self.stem(x))
        x3 = self.layer3(self.layer2(x1))
        up = F.interpolate(x3, size=x1.shape[-2:], mode="bilinear", align_corners=False)
        return self.up(torch.cat([up, x1], dim=1))
