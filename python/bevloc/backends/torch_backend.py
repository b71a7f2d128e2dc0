"""``TorchBackend``: the embedding backend on a ``BEVLocModel`` (torch, CPU or CUDA)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..models.model import BEVLocModel
from .base import EmbeddingBackend

__all__ = ["TorchBackend"]


class TorchBackend(EmbeddingBackend):
    """``TorchBackend(model, device="cpu")``: numpy in, numpy out (``EmbeddingBackend``)."""

    name = "torch"

    def __init__(self, model, device: str = "cpu") -> None:
        self.model = model.eval()
        self.cfg = model.cfg
        self.device = device

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu") -> TorchBackend:
        return cls(BEVLocModel.from_checkpoint(str(path)).to(device), device)

    @property
    def calibration(self) -> dict:  # type: ignore[override]
        return getattr(self.model, "calibration", {}) or {}

    @property
    def fine_stride(self) -> int:
        return int(self.model.fine.backbone.stride)

    @torch.no_grad()
    def frame_bev(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        img = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].to(self.device, torch.float32) / 255.0
        d = torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None]
        bev, occ = self.model.ground.frame_bevs(img, d, torch.as_tensor(K)[None], torch.as_tensor(T_base_cam)[None])
        return bev[0].cpu().numpy(), occ[0].cpu().numpy()

    @torch.no_grad()
    def encode_ground(self, bevs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        b = torch.from_numpy(np.ascontiguousarray(bevs, dtype=np.float32)).to(self.device)
        p = torch.from_numpy(np.ascontiguousarray(poses, dtype=np.float64))
        return self.model.ground.encode(b, p).cpu().numpy()

    @torch.no_grad()
    def _aerial(self, net, x: np.ndarray) -> np.ndarray:
        if len(x) == 0:
            return np.zeros((0, net.cfg.embedding_dim), dtype=np.float32)
        return net(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(self.device)).cpu().numpy()

    def encode_coarse(self, cells: np.ndarray) -> np.ndarray:
        return self._aerial(self.model.coarse, cells)

    def encode_fine(self, chips: np.ndarray) -> np.ndarray:
        return self._aerial(self.model.fine, chips)

    @torch.no_grad()
    def fine_dense(self, crops: np.ndarray, block: int, idx: np.ndarray) -> np.ndarray:
        fine = self.model.fine
        grid = fine.head.grid
        fmap = fine.backbone(torch.from_numpy(crops).to(self.device))  # (R, C, size/st, size/st)
        pooled = F.avg_pool2d(fmap, block, stride=1)
        lin = fine.head.linear
        kernel = lin.weight.reshape(lin.out_features, fmap.shape[1], grid, grid)
        raw = F.conv2d(pooled, kernel, lin.bias, dilation=block)  # (R, D, 2m+1, 2m+1): un-normalised embeddings
        t = torch.from_numpy(np.asarray(idx)).to(raw.dtype)
        gu, gv = torch.meshgrid(t, t, indexing="ij")
        sample = torch.stack([gv, gu], dim=-1)[None].expand(len(crops), -1, -1, -1)  # grid_sample: x = last axis
        emb = F.grid_sample(raw, sample.to(raw.device), mode="bilinear", align_corners=True)
        return F.normalize(emb, dim=1).cpu().numpy()

