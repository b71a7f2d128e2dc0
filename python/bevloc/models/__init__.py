"""Networks of BEVLoc: the ground encoder, the aerial coarse and fine encoders, checkpoints."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from .aerial import AerialConfig, AerialEncoder
from .backbones import BACKBONES, BackboneConfig, build_backbone
from .checkpoint import FORMAT_VERSION, load_checkpoint, save_checkpoint
from .config import ModelConfig
from .ground import GroundConfig, GroundEncoder

__all__ = [
    "BACKBONES",
    "DEFAULT_CHECKPOINT",
    "default_checkpoint",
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


#: the shipped default model (the small configuration trained on the synthetic standard set;
#: ``configs/small.yaml`` says how)
DEFAULT_CHECKPOINT = Path(__file__).with_name("default-small.pt")


def default_checkpoint() -> Path:
    """The path of the shipped default checkpoint; CheckpointError when the install lacks it."""
    if not DEFAULT_CHECKPOINT.is_file():
        from ..errors import CheckpointError

        raise CheckpointError(f"the shipped default model {DEFAULT_CHECKPOINT} is missing from this install; "
                              "pass --checkpoint CKPT or --classical")
    return DEFAULT_CHECKPOINT


class BEVLocModel(nn.Module):
    """The three networks together: ``ground`` (E_G), ``coarse`` (E_AC), ``fine`` (E_AF)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ground = GroundEncoder(cfg.ground)
        self.coarse = AerialEncoder(cfg.coarse)
        self.fine = AerialEncoder(cfg.fine)
        #: inference calibration stored with the weights (e.g. {"temperature": T}); see
        #: ``bevloc.matching.calibrate``
        self.calibration: dict = {}

    def forward(
        self,
        ground: tuple[torch.Tensor, ...] | None = None,
        coarse: torch.Tensor | None = None,
        fine: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        """All three encoders in one call (what DDP needs to synchronise their gradients).

        ground: the ``GroundEncoder.forward`` arguments (images, depth, K, T_base_cam, poses);
        coarse: map-aligned cells [M x 3 x S x S]; fine: robot-aligned chips [F x 3 x S x S]
        -> (E_G [N x D], E_AC [M x D], E_AF [F x D]), None for an input that is None.
        """
        e_g = self.ground(*ground) if ground is not None else None
        e_c = self.coarse(coarse) if coarse is not None else None
        e_f = self.fine(fine) if fine is not None else None
        return e_g, e_c, e_f

    @classmethod
    def from_checkpoint(cls, path: str, expected: ModelConfig | None = None) -> BEVLocModel:
        """Build the model a checkpoint describes and load its weights."""
        cfg, payload = load_checkpoint(path, expected)
        model = cls(cfg)
        missing, unexpected = model.load_state_dict(payload["model"], strict=False)
        if missing or unexpected:
            from ..errors import CheckpointError

            raise CheckpointError(f"checkpoint: {path} weights do not fit: missing {missing[:5]}, unexpected {unexpected[:5]}")
        model.calibration = dict(payload.get("calibration") or {})
        return model

    def save(self, path: str, **extra) -> None:
        """Weights, config and calibration (no optimizer state) to ``path``, atomically."""
        extra.setdefault("calibration", self.calibration)
        save_checkpoint(path, self.cfg, self.state_dict(), **extra)
