"""Networks of BEVLoc: the ground encoder, the aerial coarse and fine encoders, checkpoints."""

from __future__ import annotations

import torch
from torch import nn

from .aerial import AerialConfig, AerialEncoder
from .backbones import BACKBONES, BackboneConfig, build_backbone
from .checkpoint import FORMAT_VERSION, load_checkpoint, save_checkpoint
from .config import ModelConfig
from .ground import GroundConfig, GroundEncoder

__all__ = [
    "BACKBONES",
    "AerialConfig",
    "AerialEncoder",
    "BackboneConfig",
    "BEVLocModel",
    "FORMAT_VERSION",
    "GroundConfig",
    "GroundEncoder",
    "ModelConfig",
    "build_backbone",
    "load_checkpoint",
    "save_checkpoint",
]


class BEVLocModel(nn.Module):
    """The three networks together: ``ground`` (E_G), ``coarse`` (E_AC), ``fine`` (E_AF)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ground = GroundEncoder(cfg.ground)
        self.coarse = AerialEncoder(cfg.coarse)
        self.fine = AerialEncoder(cfg.fine)

    @classmethod
    def from_checkpoint(cls, path: str, expected: ModelConfig | None = None) -> BEVLocModel:
        """Build the model a checkpoint describes and load its weights."""
        cfg, payload = load_checkpoint(path, expected)
        model = cls(cfg)
        missing, unexpected = model.load_state_dict(payload["model"], strict=False)
        if missing or unexpected:
            from ..errors import CheckpointError

            raise CheckpointError(f"checkpoint: {path} weights do not fit: missing {missing[:5]}, unexpected {unexpected[:5]}")
        return model

    def save(self, path: str, **extra) -> None:
        save_checkpoint(path, self.cfg, self.state_dict(), **extra)
