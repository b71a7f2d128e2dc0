"""Networks of BEVLoc: the ground encoder, the aerial coarse and fine encoders, checkpoints.

The package exports what imports without torch: the configuration (``ModelConfig`` and its parts)
and the shipped model's paths. The networks and the checkpoint file need torch (or safetensors'
torch side) and are imported from their modules: ``bevloc.models.model.BEVLocModel``,
``bevloc.models.ground.GroundEncoder``, ``bevloc.models.aerial.AerialEncoder``,
``bevloc.models.backbones.build_backbone``, ``bevloc.models.checkpoint`` (``load_checkpoint``,
``save_checkpoint``, ``read_checkpoint_meta``, ``FORMAT_VERSION``), and the dense mode's networks
``bevloc.models.dense`` (``DenseMatcherNet``, ``load_dense``).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import CheckpointError
from .config import BACKBONES, AerialConfig, BackboneConfig, GroundConfig, ModelConfig

__all__ = [
    "BACKBONES",
    "DEFAULT_CHECKPOINT",
    "DEFAULT_ONNX",
    "DEFAULT_DENSE_CHECKPOINT",
    "DEFAULT_DENSE_ONNX",
    "default_checkpoint",
    "default_dense_checkpoint",
    "default_onnx",
    "AerialConfig",
    "BackboneConfig",
    "GroundConfig",
    "ModelConfig",
]

#: the shipped default model (the small configuration trained on the synthetic standard set;
#: ``configs/small.yaml`` says how): weights and calibration, safetensors (``checkpoint`` module doc)
DEFAULT_CHECKPOINT = Path(__file__).with_name("default-small.safetensors")
#: the same model exported to ONNX (``bevloc.backends.onnx_export``), for the torch-free backend
DEFAULT_ONNX = Path(__file__).with_name("default-small.onnx")
#: the shipped dense-mode model (``bevloc.models.dense``; ``configs/dense.yaml`` says how it was trained)
DEFAULT_DENSE_CHECKPOINT = Path(__file__).with_name("default-dense.safetensors")
#: the same model exported to ONNX (``bevloc.models.dense.export_dense_onnx``), for the torch-free install
DEFAULT_DENSE_ONNX = Path(__file__).with_name("default-dense.onnx")


def default_checkpoint() -> Path:
    """The path of the shipped default checkpoint; CheckpointError when the install lacks it."""
    if not DEFAULT_CHECKPOINT.is_file():
        raise CheckpointError(f"the shipped default model {DEFAULT_CHECKPOINT} is missing from this install; "
                              "pass --checkpoint CKPT or --classical")
    return DEFAULT_CHECKPOINT


def default_onnx() -> Path:
    """The folder of the shipped default model's ONNX export; CheckpointError when missing."""
    if not (DEFAULT_ONNX / "manifest.json").is_file():
        raise CheckpointError(f"the shipped ONNX model {DEFAULT_ONNX} is missing from this install; "
                              "pass --checkpoint ONNX_DIR (from `bevloc export --onnx`) or --classical")
    return DEFAULT_ONNX


def default_dense_checkpoint() -> Path:
    """The path of the shipped dense-mode model; CheckpointError when the install lacks it."""
    if not DEFAULT_DENSE_CHECKPOINT.is_file():
        raise CheckpointError(f"the shipped dense model {DEFAULT_DENSE_CHECKPOINT} is missing from this install; "
                              "pass --checkpoint DENSE.safetensors (bevloc train-dense) or another --mode")
    return DEFAULT_DENSE_CHECKPOINT
