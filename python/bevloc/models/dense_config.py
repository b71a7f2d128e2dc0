"""What the dense mode's model is, without torch: ``DenseNetConfig``, the checkpoint kind, and the
tests that tell a dense model (a ``bevloc train-dense`` safetensors file, or its ONNX export
folder) from a BEVLoc one (``bevloc.models.dense`` has the networks)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError

__all__ = ["DENSE_KIND", "DenseNetConfig", "is_dense_checkpoint", "is_dense_onnx"]

#: the format of a dense model: a safetensors file's metadata ``bevloc.format`` and an ONNX
#: export's ``manifest.json`` ``format``
DENSE_KIND = "bevloc-dense/1"


@dataclass(frozen=True)
class DenseNetConfig:
    """Sizes of the dense matcher's networks."""

    dim: int = 16  #: feature channels per cell
    width: int = 32  #: channels of the full-resolution layers (x2 at 1/2, x2 at 1/4)
    temperature: float = 0.1  #: initial softmax temperature (learned)
    min_overlap: float = 0.5  #: offsets overlapping less of the template's weight score -inf (as the scan)

    def __post_init__(self) -> None:
        if self.dim < 1 or self.width < 1 or not self.temperature > 0 or not 0 < self.min_overlap <= 1:
            raise ConfigError(f"DenseNetConfig: dim, width >= 1, temperature > 0, 0 < min_overlap <= 1, got {self}")


def is_dense_checkpoint(path) -> bool:
    """Whether ``path`` is a safetensors file written by ``bevloc.models.dense.save_dense``."""
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="numpy") as f:
            return json.loads((f.metadata() or {}).get("bevloc", "{}")).get("format") == DENSE_KIND
    except Exception:  # noqa: BLE001 - any unreadable file is simply not one
        return False


def is_dense_onnx(path) -> bool:
    """Whether ``path`` is a folder written by ``bevloc.models.dense.export_dense_onnx``."""
    try:
        return json.loads((Path(path) / "manifest.json").read_text()).get("format") == DENSE_KIND
    except (OSError, ValueError):
        return False
