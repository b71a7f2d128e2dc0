"""The ``EmbeddingBackend`` interface (``bevloc.backends`` module doc) and what picks a backend
without loading one: whether torch is installed, whether a path is an ONNX export."""

from __future__ import annotations

import importlib.util
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

__all__ = ["EmbeddingBackend", "is_onnx_export", "torch_available"]


class EmbeddingBackend(ABC):
    """The networks of one model as numpy functions (module doc). Subclasses set ``name``,
    ``cfg`` (the ``ModelConfig``) and ``calibration`` (``{"temperature": T, ...}``)."""

    name: str = "?"
    cfg: Any = None
    calibration: dict = {}

    @abstractmethod
    def frame_bev(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """rgb (H, W, 3) uint8, depth (H, W) float32 m, K (3, 3), T_base_cam (4, 4) -> the frame's
        lifted BEV (C, nx, ny) float32 and its occupancy (nx, ny) bool."""

    @abstractmethod
    def encode_ground(self, bevs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Per-frame BEVs (N, B, C, nx, ny) float32, odometry poses (N, B, 3) -> E_G (N, D) float32."""

    @abstractmethod
    def encode_coarse(self, cells: np.ndarray) -> np.ndarray:
        """Map-aligned cells (M, 3, S, S) float32 in [0, 1] -> E_AC (M, D) float32."""

    @abstractmethod
    def encode_fine(self, chips: np.ndarray) -> np.ndarray:
        """Robot-aligned chips (F, 3, S, S) float32 in [0, 1] -> E_AF (F, D) float32."""

    def fine_dense(self, crops: np.ndarray, block: int, idx: np.ndarray) -> np.ndarray:
        """The dense fine mode (``LearnedConfig.fine_mode="dense"``, ``LearnedMatcher`` doc): crops
        (R, 3, S', S') -> L2-normalised chip embeddings (R, D, U, V) at the lattice offsets ``idx``
        (U,) (in [-1, 1] of the feature lattice); only the torch backend has it."""
        raise ConfigError(f"LearnedConfig.fine_mode: 'dense' needs the torch backend (this is {self.name}); use fine_mode='chips'")

    @property
    @abstractmethod
    def fine_stride(self) -> int:
        """Output stride of the fine backbone (the dense mode's lattice)."""


def torch_available() -> bool:
    """Whether torch can be imported (without importing it)."""
    return importlib.util.find_spec("torch") is not None


def is_onnx_export(path: str | Path) -> bool:
    """Whether ``path`` is an ONNX export folder (or its ``manifest.json``)."""
    p = Path(path)
    return (p.is_dir() and (p / "manifest.json").is_file()) or (p.name == "manifest.json" and p.is_file())
