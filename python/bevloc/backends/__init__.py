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
  ``bevloc.backends.onnx_export`` (four graphs: the ground image backbone, the ground BEV trunk +
  head, the coarse and the fine aerial encoders); the lifting and the temporal stack are the Rust
  kernels ``bevloc.geometry.lift_bev`` / ``temporal_stack`` (the same numbers as the torch ops,
  tested). Needs no torch.

``load_backend(checkpoint, backend)`` picks one: ``"torch"``, ``"onnx"`` or ``"auto"`` (torch when
it is importable, else ONNX; an ONNX export folder always runs on ONNX).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from ..errors import CheckpointError, ConfigError
from ..models import default_checkpoint, default_onnx
from ..models.checkpoint import read_checkpoint_meta
from .base import EmbeddingBackend, is_onnx_export, torch_available
from .onnx_backend import OnnxBackend

__all__ = ["BACKENDS", "EmbeddingBackend", "OnnxBackend", "as_backend", "is_onnx_export", "load_backend", "torch_available"]

BACKENDS = ("auto", "torch", "onnx")


def as_backend(model: Any) -> EmbeddingBackend:
    """``model`` as an EmbeddingBackend: a backend is returned as is, a ``BEVLocModel`` wrapped
    in a ``TorchBackend``."""
    if isinstance(model, EmbeddingBackend):
        return model
    from .torch_backend import TorchBackend  # torch: not loaded on the torch-free (ONNX) path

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
        from .torch_backend import TorchBackend  # torch: see as_backend

        return TorchBackend.from_checkpoint(checkpoint or default_checkpoint())
    if checkpoint is None:
        return OnnxBackend(default_onnx())
    if not onnx_ckpt:
        read_checkpoint_meta(checkpoint)  # refuses a pickle (with the conversion hint) or a non-checkpoint
        raise CheckpointError(f"checkpoint: {checkpoint} is a torch (safetensors) checkpoint; the onnx backend runs an ONNX export: "
                              f"bevloc export --checkpoint {checkpoint} --onnx DIR (needs bevloc[train]), then --checkpoint DIR")
    return OnnxBackend(checkpoint)
