"""Checkpoints: a versioned file holding the model config, weights and (for training) state.

Written atomically (temporary file in the same folder, then ``os.replace``): a crash mid-write
leaves the previous checkpoint intact. Loading checks the format version and, when the caller
gives an expected config, names every mismatched field.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from .._atomic import atomic_path
from ..errors import CheckpointError
from .config import ModelConfig, diff_configs, from_dict, to_dict

__all__ = ["FORMAT_VERSION", "save_checkpoint", "load_checkpoint"]

#: bump when the file layout changes incompatibly
FORMAT_VERSION = 1


def save_checkpoint(path: str | Path, config: ModelConfig, model_state: dict[str, torch.Tensor], **extra: Any) -> Path:
    """Write {format, config, model, **extra} to ``path`` atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": "bevloc-checkpoint", "version": FORMAT_VERSION, "config": to_dict(config), "model": model_state, **extra}
    with atomic_path(path) as tmp:
        with tmp.open("wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
    return path


def load_checkpoint(path: str | Path, expected: ModelConfig | None = None) -> tuple[ModelConfig, dict[str, Any]]:
    """Read a checkpoint -> (its ModelConfig, the whole payload).

    Raises CheckpointError when the file is missing, unreadable, not a bevloc checkpoint, of another
    format version, or (with ``expected``) made with a different config — naming the fields.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint: no such file {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint: cannot read {path}: {e}") from e
    if not isinstance(payload, dict) or payload.get("format") != "bevloc-checkpoint":
        raise CheckpointError(f"checkpoint: {path} is not a bevloc checkpoint")
    if payload.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint: {path} has format version {payload.get('version')}, this bevloc reads {FORMAT_VERSION}")
    config = from_dict(ModelConfig, payload["config"], "config")
    if expected is not None:
        diffs = diff_configs(to_dict(expected), payload["config"])
        if diffs:
            raise CheckpointError(f"checkpoint: {path} was made with another configuration: " + "; ".join(diffs))
    return config, payload
