"""``OnnxBackend``: the embedding backend on ONNX Runtime (CPU provider), without torch.

Runs an export of ``bevloc.backends.onnx_export`` (its module doc lists the graphs and the
manifest). The ground side between the two ground graphs is the Rust kernels: the backbone's
feature map is cropped to ``H // stride`` x ``W // stride`` cells and lifted with
``bevloc.geometry.lift_bev``; a window's per-frame BEVs are stacked with
``bevloc.geometry.temporal_stack`` (the numbers of the torch ops in ``bevloc.lift``, tested).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from .. import geometry
from ..config import from_dict
from ..errors import CheckpointError, ConfigError, ShapeError
from ..models.config import ModelConfig
from .base import EmbeddingBackend

__all__ = ["OnnxBackend", "read_manifest"]

MANIFEST_FORMAT = "bevloc-onnx"
MANIFEST_VERSION = 1
GRAPHS = ("ground_image", "ground_bev", "coarse", "fine")


def read_manifest(path: str | Path) -> tuple[Path, dict]:
    """(folder, manifest) of an ONNX export folder (or its manifest.json); CheckpointError when it
    is not one, is of another version, or a graph is missing or altered (sha256)."""
    p = Path(path)
    folder = p.parent if p.name == "manifest.json" else p
    mpath = folder / "manifest.json"
    if not mpath.is_file():
        raise CheckpointError(f"checkpoint: {folder} is not an ONNX export (no manifest.json); make one with bevloc export --onnx")
    try:
        manifest = json.loads(mpath.read_text())
    except ValueError as e:
        raise CheckpointError(f"checkpoint: {mpath} is not valid JSON: {e}") from e
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise CheckpointError(f"checkpoint: {mpath} is not a bevloc ONNX manifest")
    if manifest.get("version") != MANIFEST_VERSION:
        raise CheckpointError(f"checkpoint: {mpath} has version {manifest.get('version')}, this bevloc reads {MANIFEST_VERSION}")
    graphs = manifest.get("graphs") or {}
    for name in GRAPHS:
        entry = graphs.get(name)
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
            raise CheckpointError(f"checkpoint: {mpath} lacks the graph {name!r}")
        f = folder / entry["file"]
        if Path(entry["file"]).name != entry["file"] or not f.is_file():
            raise CheckpointError(f"checkpoint: {folder}: the graph file {entry['file']!r} of {name!r} is missing")
        if hashlib.sha256(f.read_bytes()).hexdigest() != entry.get("sha256"):
            raise CheckpointError(f"checkpoint: {f} does not match the sha256 in its manifest (damaged or altered)")
    return folder, manifest


class OnnxBackend(EmbeddingBackend):
    """``OnnxBackend(folder, threads=None)``: an ONNX export on ONNX Runtime's CPU provider.
    ``threads``: intra-op threads per session (None = ONNX Runtime's default)."""

    name = "onnx"

    def __init__(self, folder: str | Path, threads: int | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise ConfigError("the onnx backend needs the package onnxruntime (pip install onnxruntime)") from e
        self.folder, self.manifest = read_manifest(folder)
        self.cfg: ModelConfig = from_dict(ModelConfig, self.manifest["config"], "config")
        self.calibration = dict(self.manifest.get("calibration") or {})
        self.ground_stride = int(self.manifest["ground_stride"])
        self._fine_stride = int(self.manifest["fine_stride"])
        opts = ort.SessionOptions()
        if threads is not None:
            opts.intra_op_num_threads = int(threads)
        opts.log_severity_level = 3
        self._sessions = {}
        for name in GRAPHS:
            entry = self.manifest["graphs"][name]
            try:
                self._sessions[name] = ort.InferenceSession(str(self.folder / entry["file"]), sess_options=opts,
                                                            providers=["CPUExecutionProvider"])
            except Exception as e:  # noqa: BLE001 - onnxruntime raises its own error types
                raise CheckpointError(f"checkpoint: cannot load {self.folder / entry['file']}: {e}") from e

    @property
    def fine_stride(self) -> int:
        return self._fine_stride

    def _run(self, name: str, x: np.ndarray) -> np.ndarray:
        sess = self._sessions[name]
        return sess.run(None, {sess.get_inputs()[0].name: np.ascontiguousarray(x, dtype=np.float32)})[0]

    def frame_bev(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ShapeError(f"rgb: expected shape (H, W, 3), got {rgb.shape}")
        h, w = rgb.shape[:2]
        img = rgb.transpose(2, 0, 1)[None].astype(np.float32) / np.float32(255.0)
        s = self.ground_stride
        feats = self._run("ground_image", img)[0, :, : h // s, : w // s]
        g = self.cfg.ground
        return geometry.lift_bev(
            np.ascontiguousarray(feats), np.ascontiguousarray(depth, dtype=np.float32), K, T_base_cam, g.grid, stride=s,
            min_depth=g.min_depth, max_depth=g.max_depth if math.isfinite(g.max_depth) else math.inf,
        )

    def encode_ground(self, bevs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        bevs = np.asarray(bevs, dtype=np.float32)
        if bevs.ndim != 5 or bevs.shape[1] != self.cfg.ground.frames:
            raise ShapeError(f"bevs: expected shape (N, {self.cfg.ground.frames}, C, nx, ny), got {bevs.shape}")
        poses = np.asarray(poses, dtype=np.float64)
        stacked = np.stack([geometry.temporal_stack(np.ascontiguousarray(b), p, self.cfg.ground.grid) for b, p in zip(bevs, poses)])
        return self._run("ground_bev", stacked)

    def _aerial(self, name: str, x: np.ndarray, dim: int) -> np.ndarray:
        if len(x) == 0:
            return np.zeros((0, dim), dtype=np.float32)
        return self._run(name, x)

    def encode_coarse(self, cells: np.ndarray) -> np.ndarray:
        return self._aerial("coarse", cells, self.cfg.coarse.embedding_dim)

    def encode_fine(self, chips: np.ndarray) -> np.ndarray:
        return self._aerial("fine", chips, self.cfg.fine.embedding_dim)
