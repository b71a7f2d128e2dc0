"""``OnnxDenseNet``: the dense mode's two networks (``bevloc.models.dense``) on ONNX Runtime's CPU
provider, without torch — an ``export_dense_onnx`` folder (``manifest.json``, ``ground.onnx``,
``aerial.onnx``) with the interface ``DenseMatcher`` calls (``features``, ``temperature``, ``cfg``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import CheckpointError, ConfigError
from ..models.dense_config import DENSE_KIND, DenseNetConfig

__all__ = ["OnnxDenseNet"]


class OnnxDenseNet:
    """``OnnxDenseNet(folder, threads=None)``; ``threads``: intra-op threads per session."""

    name = "onnx"
    kind = DENSE_KIND

    def __init__(self, folder: str | Path, threads: int | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise ConfigError("the dense mode without torch needs onnxruntime (pip install onnxruntime)") from e
        self.folder = Path(folder)
        try:
            manifest = json.loads((self.folder / "manifest.json").read_text())
        except (OSError, ValueError) as e:
            raise CheckpointError(f"dense ONNX model: cannot read {self.folder / 'manifest.json'}: {e}") from e
        if manifest.get("format") != DENSE_KIND:
            raise CheckpointError(f"dense ONNX model: {self.folder} is not a dense-matcher export (format {manifest.get('format')!r})")
        self.cfg = DenseNetConfig(**manifest["config"])
        self.temperature = float(manifest["temperature"])
        opts = ort.SessionOptions()
        if threads is not None:
            opts.intra_op_num_threads = int(threads)
        opts.log_severity_level = 3
        self._sessions = {}
        for name, file in manifest["graphs"].items():
            try:
                self._sessions[name] = ort.InferenceSession(str(self.folder / file), sess_options=opts, providers=["CPUExecutionProvider"])
            except Exception as e:  # noqa: BLE001 - onnxruntime raises its own error types
                raise CheckpointError(f"dense ONNX model: cannot load {self.folder / file}: {e}") from e

    def eval(self) -> "OnnxDenseNet":
        return self

    def features(self, colour: np.ndarray, weight: np.ndarray, target: np.ndarray, target_mask: np.ndarray):
        """As ``DenseMatcherNet.features``."""
        f32 = lambda z: np.ascontiguousarray(z, dtype=np.float32)[None]  # noqa: E731
        t, a = self._sessions["ground"].run(None, {"colour": f32(colour), "weight": f32(weight)})
        (x,) = self._sessions["aerial"].run(None, {"aerial": f32(target), "valid": f32(target_mask)})
        return t[0], a[0], x[0]
