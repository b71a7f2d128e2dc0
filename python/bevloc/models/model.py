"""``BEVLocModel``: the three networks of BEVLoc together (torch)."""

from __future__ import annotations

import torch
from torch import nn

from ..errors import CheckpointError
from .aerial import AerialEncoder
from .checkpoint import load_checkpoint, save_checkpoint
from .config import ModelConfig
from .ground import GroundEncoder

__all__ = ["BEVLocModel"]


class BEVLocModel(nn.Module):
    """The three networks together: ``ground`` (E_G), ``coarse`` (E_AC), ``fine`` (E_AF)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ground = GroundEncoder(cfg.ground)
        self.coarse = AerialEncoder(cfg.coarse)
        self.fine = AerialEncoder(cfg.fine)
        #: inference calibration stored with the weights (e.g. {"temperature": T}); see
        #: ``bevloc.train.calibrate``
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
            raise CheckpointError(f"checkpoint: {path} weights do not fit: missing {missing[:5]}, unexpected {unexpected[:5]}")
        model.calibration = dict(payload.get("calibration") or {})
        return model

    def save(self, path: str, **extra) -> None:
        """Weights, config and calibration (no optimizer state) to ``path``, atomically."""
        extra.setdefault("calibration", self.calibration)
        save_checkpoint(path, self.cfg, self.state_dict(), **extra)
