"""Networks of BEVLoc: the ground encoder, the aerial coarse and fine encoders, checkpoints.

The configuration (``ModelConfig`` and its parts), the checkpoint header reader and the shipped
model's paths import without torch; the networks (``BEVLocModel``, the encoders, the backbones)
and the checkpoint reader/writer need it and are imported on first use.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from .config import BACKBONES, AerialConfig, BackboneConfig, GroundConfig, ModelConfig

__all__ = [
    "BACKBONES",
    "DEFAULT_CHECKPOINT",
    "DEFAULT_ONNX",
    "default_checkpoint",
    "default_onnx",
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
    "read_checkpoint_meta",
    "save_checkpoint",
]

#: names served lazily (they import torch or safetensors), and their modules
_LAZY = {
    "AerialEncoder": ".aerial",
    "GroundEncoder": ".ground",
    "build_backbone": ".backbones",
    "BEVLocModel": ".model",
    "FORMAT_VERSION": ".checkpoint",
    "load_checkpoint": ".checkpoint",
    "read_checkpoint_meta": ".checkpoint",
    "save_checkpoint": ".checkpoint",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: the shipped default model (the small configuration trained on the synthetic standard set;
#: ``configs/small.yaml`` says how): weights and calibration, safetensors (``checkpoint`` module doc)
DEFAULT_CHECKPOINT = Path(__file__).with_name("default-small.safetensors")
#: the same model exported to ONNX (``bevloc.models.onnx_export``), for the torch-free backend
DEFAULT_ONNX = Path(__file__).with_name("default-small.onnx")


def default_checkpoint() -> Path:
    """The path of the shipped default checkpoint; CheckpointError when the install lacks it."""
    if not DEFAULT_CHECKPOINT.is_file():
        from ..errors import CheckpointError

        raise CheckpointError(f"the shipped default model {DEFAULT_CHECKPOINT} is missing from this install; "
                              "pass --checkpoint CKPT or --classical")
    return DEFAULT_CHECKPOINT


def default_onnx() -> Path:
    """The folder of the shipped default model's ONNX export; CheckpointError when missing."""
    if not (DEFAULT_ONNX / "manifest.json").is_file():
        from ..errors import CheckpointError

        raise CheckpointError(f"the shipped ONNX model {DEFAULT_ONNX} is missing from this install; "
                              "pass --checkpoint ONNX_DIR (from `bevloc export --onnx`) or --classical")
    return DEFAULT_ONNX
