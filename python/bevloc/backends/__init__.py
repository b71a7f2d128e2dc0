"""Embedding backends: what the learned localization asks of the networks, in numpy.

The learned matcher (``bevloc.matching.learned``) never touches a framework: it asks an
``EmbeddingBackend`` for

* ``frame_bev(rgb, depth, K, T_base_cam) -> (bev (C, nx, ny) float32, occupancy (nx, ny) bool)``:
  one frame's image features lifted to the BEV grid (the ground backbone, then the lifting);
* ``encode_ground(bevs (N, B, C, nx, ny), poses (N, B, 3)) -> E_G (N, D)``: a window's per-frame
  BEVs stacked in its last frame (the temporal stack) and encoded (BEV trunk + embedding head);
* ``encode_coarse(cells (M, 3, S, S)) -> E_AC (M, D)`` and ``encode_fine(chips (F, 3, S, S)) ->
  E_AF (F, D)``: aerial cells and robot-aligned chips, RGB in [0, 1], channels first.

Two implementations:

* ``TorchBackend`` (``bevloc.backends.torch_backend``): a ``BEVLocModel`` from a safetensors
  checkpoint; the lifting and stack are the differentiable torch ops of ``bevloc.lift``.
* ``OnnxBackend`` (``bevloc.backends.onnx_backend``): ONNX Runtime (CPU provider) on an export of
  ``bevloc.models.onnx_export`` (four graphs: the ground image backbone, the ground BEV trunk +
  head, the coarse and the fine aerial encoders); the lifting and the temporal stack are the Rust
  kernels ``bevloc.geometry.lift_bev`` / ``temporal_stack`` (the same numbers as the torch ops,
  tested). Needs no torch.

``load_backend(checkpoint, backend)`` picks one: ``"torch"``, ``"onnx"`` or ``"auto"`` (torch when
it is importable, else ONNX; an ONNX export folder always runs on ONNX).
"""

from __future__ import annotations

import importlib.util
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import CheckpointError, ConfigError

__all__ = ["BACKENDS", "EmbeddingBackend", "as_backend", "is_onnx_export", "load_backend", "torch_available"]

BACKENDS = ("auto", "torch", "onnx")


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


def as_backend(model: Any) -> EmbeddingBackend:
    """``model`` as an EmbeddingBackend: a backend is returned as is, a ``BEVLocModel`` wrapped
    in a ``TorchBackend``."""
    if isinstance(model, EmbeddingBackend):
        return model
    from .torch_backend import TorchBackend

    return TorchBackend(model)


def load_backend(checkpoint: str | Path | None = None, backend: Literal["auto", "torch", "onnx"] = "auto") -> EmbeddingBackend:
    """The backend that runs ``checkpoint`` (None = the shipped default model).

    ``checkpoint``: a safetensors checkpoint (torch) or an ONNX export folder (onnx). Raises
    CheckpointError for a file the chosen backend cannot run (a pickle, an export for the other
    backend) and ConfigError for an unknown backend or ``"torch"`` without torch installed."""
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if checkpoint is not None and not Path(checkpoint).exists():
        raise CheckpointError(f"checkpoint: no such file or folder {checkpoint}")
    onnx_ckpt = checkpoint is not None and is_onnx_export(checkpoint)
    if backend == "auto":
        backend = "onnx" if onnx_ckpt or not torch_available() else "torch"
    if backend == "torch":
        if onnx_ckpt:
            raise CheckpointError(f"checkpoint: {checkpoint} is an ONNX export; run it with --backend onnx (or auto), or pass the "
                                  "safetensors checkpoint it was exported from")
        if not torch_available():
            raise ConfigError("--backend torch: torch is not installed; install bevloc[train], or use --backend onnx")
        from ..models import default_checkpoint
        from .torch_backend import TorchBackend

        return TorchBackend.from_checkpoint(checkpoint or default_checkpoint())
    from .onnx_backend import OnnxBackend

    if checkpoint is None:
        from ..models import default_onnx

        return OnnxBackend(default_onnx())
    if not onnx_ckpt:
        from ..models.checkpoint import read_checkpoint_meta

        read_checkpoint_meta(checkpoint)  # refuses a pickle (with the conversion hint) or a non-checkpoint
        raise CheckpointError(f"checkpoint: {checkpoint} is a torch (safetensors) checkpoint; the onnx backend runs an ONNX export: "
                              f"bevloc export --checkpoint {checkpoint} --onnx DIR (needs bevloc[train]), then --checkpoint DIR")
    return OnnxBackend(checkpoint)
