"""Checkpoints: one safetensors file holding the weights, the configuration and (for training) state.

Nothing here unpickles: a checkpoint is read by parsing a JSON header and raw tensor bytes, so a
file from a stranger cannot run code on ``bevloc localize --checkpoint FILE``.

File layout (``format`` "bevloc-checkpoint", ``version`` 2; any file name, ``.safetensors`` by
convention), a `safetensors <https://github.com/huggingface/safetensors>`_ file:

* tensors ``model/<name>``: the model's ``state_dict`` (float32 weights, BN buffers);
* tensors ``state/<n>``: tensors of the training state (optimiser moments, the torch RNG state);
* metadata key ``bevloc``: one JSON document ``{"format", "version", "config": ModelConfig as a
  dict, "extra": {...}}``. ``extra`` holds everything else a caller saved: the ``calibration`` of
  the learned registration (``{"temperature": T, ...}``), ``training`` records, and for a
  training checkpoint ``step``, ``epoch``, ``optimizer``, ``scheduler``, ``rng``. Values are JSON
  except for three tagged forms: ``{"$tensor": "state/3"}`` (a tensor of the file),
  ``{"$ndarray": "state/4", "dtype": "uint32"}`` (a numpy array) and ``{"$tuple": [...]}``;
  a dict whose keys are not all plain strings is ``{"$dict": [[key, value], ...]}``.

Written atomically (temporary file in the same folder, then ``os.replace``): a crash mid-write
leaves the previous checkpoint intact. Loading checks the format version and, when the caller
gives an expected config, names every mismatched field.

Old (version 1) checkpoints were ``torch.save`` pickles. They are refused with a message naming
``bevloc convert --trust-pickle OLD NEW``, the only place that unpickles (``convert_pickled``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_path
from ..config import diff_configs, from_dict, to_dict
from ..errors import CheckpointError
from .config import ModelConfig

__all__ = ["FORMAT_VERSION", "save_checkpoint", "load_checkpoint", "read_checkpoint_meta", "convert_pickled", "is_pickle_file"]

#: bump when the file layout changes incompatibly (1: torch.save pickle; 2: safetensors + JSON)
FORMAT_VERSION = 2

_META_KEY = "bevloc"
_MODEL = "model/"
_STATE = "state/"


def is_pickle_file(path: str | Path) -> bool:
    """Whether ``path`` starts like a ``torch.save`` zip archive or a raw pickle (protocol >= 2)."""
    with Path(path).open("rb") as f:
        head = f.read(4)
    return head.startswith(b"PK\x03\x04") or (len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5)


def _refuse_pickle(path: Path) -> CheckpointError:
    return CheckpointError(
        f"checkpoint: {path} is a pickled (torch.save) file; bevloc no longer reads pickles because loading one can run "
        f"arbitrary code. If you trust where it came from, convert it once: bevloc convert --trust-pickle {path} NEW.safetensors"
    )


# -- the JSON tree codec ----------------------------------------------------------------------
def _encode(value: Any, tensors: dict, where: str) -> Any:
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if type(value).__module__.startswith("torch") and hasattr(value, "detach"):
        key = f"{_STATE}{len(tensors)}"
        tensors[key] = value.detach().cpu().contiguous().clone()
        return {"$tensor": key}
    if isinstance(value, np.ndarray):
        import torch

        key = f"{_STATE}{len(tensors)}"
        a = value.astype(np.int64) if value.dtype.kind == "u" and value.dtype.itemsize > 1 else value
        tensors[key] = torch.from_numpy(np.ascontiguousarray(a)).clone()
        return {"$ndarray": key, "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return {"$tuple": [_encode(v, tensors, f"{where}[{i}]") for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(v, tensors, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("$") for k in value):
            return {k: _encode(v, tensors, f"{where}.{k}") for k, v in value.items()}
        return {"$dict": [[_encode(k, tensors, where), _encode(v, tensors, f"{where}[{k!r}]")] for k, v in value.items()]}
    raise CheckpointError(f"checkpoint: cannot store {where} of type {type(value).__name__} (only JSON values, tensors and arrays)")


def _decode(value: Any, tensors: Any, where: str) -> Any:
    if isinstance(value, list):
        return [_decode(v, tensors, where) for v in value]
    if not isinstance(value, dict):
        return value
    if "$tensor" in value or "$ndarray" in value:
        key = value.get("$tensor", value.get("$ndarray"))
        if not isinstance(key, str) or key not in tensors:
            raise CheckpointError(f"checkpoint: {where} refers to a missing tensor {key!r}")
        t = tensors[key]
        if "$ndarray" in value:
            arr = t.numpy() if hasattr(t, "numpy") else np.asarray(t)
            return arr.astype(np.dtype(str(value.get("dtype"))))
        return t
    if "$tuple" in value:
        return tuple(_decode(v, tensors, where) for v in value["$tuple"])
    if "$dict" in value:
        return {_hashable(_decode(k, tensors, where)): _decode(v, tensors, where) for k, v in value["$dict"]}
    return {k: _decode(v, tensors, f"{where}.{k}") for k, v in value.items()}


def _hashable(k: Any) -> Any:
    return tuple(_hashable(v) for v in k) if isinstance(k, list) else k


# -- write / read -------------------------------------------------------------------------------
def save_checkpoint(path: str | Path, config: ModelConfig, model_state: dict, **extra: Any) -> Path:
    """Write the model ``state_dict``, ``config`` and ``extra`` (JSON values, tensors, arrays,
    tuples, e.g. an optimiser's ``state_dict``) to ``path`` atomically; returns the path."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors: dict = {}
    encoded_extra = _encode(dict(extra), tensors, "extra")
    for name, t in model_state.items():
        tensors[_MODEL + name] = t.detach().cpu().contiguous().clone()
    header = {"format": "bevloc-checkpoint", "version": FORMAT_VERSION, "config": to_dict(config), "extra": encoded_extra}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={_META_KEY: json.dumps(header)})
        with tmp.open("rb+") as f:
            os.fsync(f.fileno())
    return path


def _open_header(path: Path, expected: ModelConfig | None) -> tuple[ModelConfig, dict]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint: no such file {path}")
    if is_pickle_file(path):
        raise _refuse_pickle(path)
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="numpy") as f:
            meta = f.metadata() or {}
    except Exception as e:  # noqa: BLE001 - safetensors raises its own error types
        raise CheckpointError(f"checkpoint: cannot read {path}: not a safetensors file ({e})") from e
    try:
        header = json.loads(meta[_META_KEY])
    except (KeyError, ValueError) as e:
        raise CheckpointError(f"checkpoint: {path} is not a bevloc checkpoint (no '{_META_KEY}' metadata)") from e
    if not isinstance(header, dict) or header.get("format") != "bevloc-checkpoint":
        raise CheckpointError(f"checkpoint: {path} is not a bevloc checkpoint")
    if header.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint: {path} has format version {header.get('version')}, this bevloc reads {FORMAT_VERSION}")
    config = from_dict(ModelConfig, header["config"], "config")
    if expected is not None:
        # the parsed config, not the stored dict: a field added since the file was written takes
        # its default on both sides
        diffs = diff_configs(to_dict(expected), to_dict(config))
        if diffs:
            raise CheckpointError(f"checkpoint: {path} was made with another configuration: " + "; ".join(diffs))
    return config, header


def read_checkpoint_meta(path: str | Path, expected: ModelConfig | None = None) -> tuple[ModelConfig, dict[str, Any]]:
    """The config and the JSON part of ``extra`` (tensors left as their tags) without torch."""
    config, header = _open_header(Path(path), expected)
    return config, dict(header.get("extra") or {})


def load_checkpoint(path: str | Path, expected: ModelConfig | None = None) -> tuple[ModelConfig, dict[str, Any]]:
    """Read a checkpoint -> (its ModelConfig, payload ``{"model": state_dict, "config": dict, **extra}``).

    Raises CheckpointError when the file is missing, unreadable, a pickle (see the module doc), not
    a bevloc checkpoint, of another format version, or (with ``expected``) made with a different
    config — naming the fields.
    """
    from safetensors.torch import load_file

    path = Path(path)
    config, header = _open_header(path, expected)
    try:
        tensors = load_file(str(path))
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint: cannot read the tensors of {path}: {e}") from e
    model = {k[len(_MODEL):]: v for k, v in tensors.items() if k.startswith(_MODEL)}
    extra = _decode(header.get("extra") or {}, tensors, "extra")
    if not isinstance(extra, dict):
        raise CheckpointError(f"checkpoint: {path} has a malformed header")
    return config, {**extra, "format": "bevloc-checkpoint", "version": FORMAT_VERSION, "config": header["config"], "model": model}


def convert_pickled(old: str | Path, new: str | Path) -> Path:
    """Rewrite a version-1 (``torch.save`` pickle) checkpoint as a version-2 file.

    UNPICKLES ``old``, which can run arbitrary code: only for files the caller trusts (the CLI
    asks for ``--trust-pickle``). Every entry is kept (optimiser state etc.); an entry that is not
    JSON, a tensor, an array or a tuple raises CheckpointError."""
    import torch

    old, new = Path(old), Path(new)
    if not old.is_file():
        raise CheckpointError(f"convert: no such file {old}")
    if old.resolve() == new.resolve():
        raise CheckpointError(f"convert: the output {new} must differ from the input")
    try:
        payload = torch.load(old, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"convert: cannot read {old}: {e}") from e
    if not isinstance(payload, dict) or payload.get("format") != "bevloc-checkpoint" or payload.get("version") != 1:
        raise CheckpointError(f"convert: {old} is not a version-1 bevloc checkpoint")
    config = from_dict(ModelConfig, payload["config"], "config")
    extra = {k: v for k, v in payload.items() if k not in ("format", "version", "config", "model")}
    return save_checkpoint(new, config, payload["model"], **extra)
