"""The ground branch (paper §III-B): images -> features -> lifted BEV per frame -> temporal stack
-> BEV encoder -> embedding E_G.

Gradients reach the image backbone: lifting pools the backbone's features with differentiable
torch ops (``bevloc.lift``); only the voxel indices come from the Rust kernels. (The paper's public
code detached the features, so its image encoder never trained.)
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..errors import ShapeError
from ..lift import lift_to_bev_batch, temporal_stack_torch
from .backbones import build_backbone
from .config import GroundConfig
from .heads import BevEncoder, EmbeddingHead

__all__ = ["GroundConfig", "GroundEncoder"]


class GroundEncoder(nn.Module):
    """Ground RGB-D window -> E_G.

    forward(images [N x B x 3 x H x W] RGB in [0, 1], depth [N x B x H x W] float32 metres,
    K [N x B x 3 x 3] float64 of the image grid, T_base_cam [N x B x 4 x 4] float64 camera optical ->
    base (FLU), poses [N x B x 3] odometry T_odom_base as [x, y, yaw]) -> E_G [N x D], using the
    LAST frame of each window as the reference.
    """

    def __init__(self, cfg: GroundConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = build_backbone(cfg.backbone)
        c = cfg.backbone.out_channels
        self.bev_encoder = BevEncoder(cfg.frames * c, cfg.bev_width, cfg.bev_out)
        self.head = EmbeddingHead(cfg.bev_out, cfg.embedding_dim, cfg.head_grid)

    def frame_bevs(self, images: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, T_base_cam: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-frame lifted BEVs: images [M x 3 x H x W] in [0, 1], depth [M x H x W] m, K [M x 3 x 3],
        T_base_cam [M x 4 x 4] -> (BEV [M x C x nx x ny], occupancy [M x nx x ny] bool).

        Each frame's BEV depends only on that frame, so an online localizer computes it once per
        frame and keeps the last ``frames`` of them (see ``encode``)."""
        m, _, h, w = images.shape
        ds = self.cfg.image_downsample
        s = self.backbone.stride * ds
        flat = nn.functional.avg_pool2d(images, ds) if ds > 1 else images
        feats = self.backbone(flat)[:, :, : h // s, : w // s]
        return lift_to_bev_batch(
            feats,
            depth.to(torch.float32),
            K.to(torch.float64),
            T_base_cam.to(torch.float64),
            self.cfg.grid,
            stride=s,
            min_depth=self.cfg.min_depth,
            max_depth=self.cfg.max_depth if math.isfinite(self.cfg.max_depth) else math.inf,
        )

    def stack(self, bevs: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Warp a window's per-frame BEVs [N x B x C x nx x ny] into its last frame by the odometry
        poses [N x B x 3] and stack them channel-wise -> BEV_G [N x (B*C) x nx x ny]."""
        if bevs.shape[1] != self.cfg.frames:
            raise ShapeError(f"bevs: expected {self.cfg.frames} frames per window (GroundConfig.frames), got {bevs.shape[1]}")
        return torch.stack([temporal_stack_torch(bevs[i], poses[i].to(torch.float64), self.cfg.grid) for i in range(len(bevs))])

    def encode(self, bevs: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """E_G [N x D] from per-frame BEVs [N x B x C x nx x ny] and poses [N x B x 3]."""
        return self.head(self.bev_encoder(self.stack(bevs, poses)))

    def bev(self, images: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, T_base_cam: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """The stacked BEV_G [N x (B*C) x nx x ny] (arguments as in ``forward``)."""
        if images.ndim != 5 or images.shape[2] != 3:
            raise ShapeError(f"images: expected shape (N, B, 3, H, W), got {tuple(images.shape)}")
        n, b, _, h, w = images.shape
        if b != self.cfg.frames:
            raise ShapeError(f"images: expected {self.cfg.frames} frames per window (GroundConfig.frames), got {b}")
        if tuple(depth.shape) != (n, b, h, w):
            raise ShapeError(f"depth: expected shape {(n, b, h, w)}, got {tuple(depth.shape)}")
        bevs, _ = self.frame_bevs(images.reshape(n * b, 3, h, w), depth.reshape(n * b, h, w), K.reshape(n * b, 3, 3),
                                  T_base_cam.reshape(n * b, 4, 4))
        return self.stack(bevs.reshape(n, b, *bevs.shape[1:]), poses)

    def forward(self, images: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, T_base_cam: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        return self.head(self.bev_encoder(self.bev(images, depth, K, T_base_cam, poses)))
