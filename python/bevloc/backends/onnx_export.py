"""Export a ``BEVLocModel`` to ONNX for the torch-free backend (``bevloc.backends.onnx_backend``).

An export is a folder (``NAME.onnx/`` by convention) holding four graphs and a manifest:

* ``ground_image.onnx``: ``images`` [N x 3 x H x W] RGB in [0, 1] -> ``features`` [N x C x H' x W']:
  the ground encoder's image side (the ``image_downsample`` average pooling and the backbone). The
  backend crops the map to ``H // stride`` x ``W // stride`` and lifts it with the Rust kernel
  ``bevloc.geometry.lift_bev`` (the numbers of ``bevloc.lift``, tested).
* ``ground_bev.onnx``: ``bev_g`` [N x (B*C) x nx x ny] (the temporal stack, Rust
  ``bevloc.geometry.temporal_stack``) -> ``embedding`` [N x D]: the BEV trunk and embedding head.
* ``coarse.onnx`` / ``fine.onnx``: ``chips`` [N x 3 x S x S] -> ``embedding`` [N x D], resized
  (bilinear, as ``AerialEncoder``) to ``chip_px`` inside the graph.
* ``manifest.json``: ``{"format": "bevloc-onnx", "version": 1, "opset", "config" (ModelConfig as a
  dict), "calibration", "ground_stride", "fine_stride", "graphs": {name: {"file", "sha256"}}}``.

Every graph has a dynamic batch axis (the matcher batches cells and chips) and dynamic image
sides; the opset is fixed (``OPSET``). Weights are float32, stored inside each graph.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from ..config import to_dict
from ..errors import ConfigError
from .onnx_backend import MANIFEST_FORMAT, MANIFEST_VERSION

__all__ = ["OPSET", "MANIFEST_FORMAT", "MANIFEST_VERSION", "export_onnx"]

OPSET = 18


def _pool_matrix(n: int, out: int) -> torch.Tensor:
    """(out, n): row i averages the inputs of ``adaptive_avg_pool`` cell i
    (``[floor(i n / out), ceil((i + 1) n / out))``)."""
    m = torch.zeros(out, n)
    for i in range(out):
        a, b = (i * n) // out, -((-(i + 1) * n) // out)
        m[i, a:b] = 1.0 / (b - a)
    return m


class _Head(nn.Module):
    """``EmbeddingHead`` for a feature map of a fixed size: ONNX has no adaptive average pooling,
    so the pooling is two matrix products with the cells' averaging weights."""

    def __init__(self, head, hw: tuple[int, int]) -> None:
        super().__init__()
        self.linear = head.linear
        self.register_buffer("ph", _pool_matrix(hw[0], head.grid))
        self.register_buffer("pwt", _pool_matrix(hw[1], head.grid).T.contiguous())

    def forward(self, fmap: torch.Tensor) -> torch.Tensor:
        pooled = torch.matmul(torch.matmul(self.ph, fmap), self.pwt).flatten(1)
        return F.normalize(self.linear(pooled), dim=1)


class _GroundImage(nn.Module):
    def __init__(self, ground) -> None:
        super().__init__()
        self.backbone = ground.backbone
        self.ds = int(ground.cfg.image_downsample)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = F.avg_pool2d(images, self.ds) if self.ds > 1 else images
        return self.backbone(x)


class _GroundBev(nn.Module):
    def __init__(self, ground) -> None:
        super().__init__()
        g = ground.cfg
        nx, ny, _ = g.grid.shape
        self.bev_encoder = ground.bev_encoder
        with torch.no_grad():
            hw = self.bev_encoder(torch.zeros(1, g.frames * g.backbone.out_channels, nx, ny)).shape[-2:]
        self.head = _Head(ground.head, tuple(hw))

    def forward(self, bev_g: torch.Tensor) -> torch.Tensor:
        return self.head(self.bev_encoder(bev_g))


class _Aerial(nn.Module):
    """``AerialEncoder`` with the resize always in the graph (a same-size bilinear resize is exact)."""

    def __init__(self, enc) -> None:
        super().__init__()
        self.backbone, self.px = enc.backbone, int(enc.cfg.chip_px)
        with torch.no_grad():
            hw = self.backbone(torch.zeros(1, 3, self.px, self.px)).shape[-2:]
        self.head = _Head(enc.head, tuple(hw))

    def forward(self, chips: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(chips, size=(self.px, self.px), mode="bilinear", align_corners=False)
        return self.head(self.backbone(x))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _export(net: nn.Module, example: torch.Tensor, path: Path, in_name: str, out_name: str, spatial: bool) -> None:
    axes = {0: "batch", 2: "height", 3: "width"} if spatial else {0: "batch"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net.eval(), (example,), str(path), input_names=[in_name], output_names=[out_name],
                          dynamic_axes={in_name: axes, out_name: {0: "batch"} if not spatial or out_name == "embedding" else axes},
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)


def export_onnx(model, out_dir: str | Path, image_hw: tuple[int, int] = (120, 160)) -> Path:
    """Write ``model``'s four graphs and the manifest to ``out_dir`` (replaced atomically: the
    folder is written next to it, then renamed). ``image_hw``: the example image size traced
    (any size runs later). Returns the folder."""
    out_dir = Path(out_dir)
    model = model.eval().cpu()
    cfg = model.cfg
    g = cfg.ground
    h, w = image_hw
    nx, ny, _ = g.grid.shape
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        torch.manual_seed(0)
        graphs = {
            "ground_image": (_GroundImage(model.ground), torch.rand(2, 3, h, w), "images", "features", True),
            "ground_bev": (_GroundBev(model.ground), torch.rand(2, g.frames * g.backbone.out_channels, nx, ny), "bev_g", "embedding", False),
            "coarse": (_Aerial(model.coarse), torch.rand(2, 3, cfg.coarse.chip_px + 3, cfg.coarse.chip_px + 3), "chips", "embedding", True),
            "fine": (_Aerial(model.fine), torch.rand(2, 3, cfg.fine.chip_px, cfg.fine.chip_px), "chips", "embedding", True),
        }
        manifest_graphs = {}
        for name, (net, example, i, o, spatial) in graphs.items():
            path = tmp / f"{name}.onnx"
            with torch.no_grad():
                _export(net, example, path, i, o, spatial)
            manifest_graphs[name] = {"file": path.name, "sha256": _sha256(path), "input": i, "output": o}
        manifest = {
            "format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "opset": OPSET, "torch": torch.__version__,
            "config": to_dict(cfg), "calibration": dict(getattr(model, "calibration", {}) or {}),
            "ground_stride": int(model.ground.backbone.stride) * int(g.image_downsample),
            "fine_stride": int(model.fine.backbone.stride), "graphs": manifest_graphs,
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        tmp.chmod(0o755)  # mkdtemp makes 0700; the export is an ordinary folder
        if out_dir.exists():
            if not (out_dir / "manifest.json").is_file() and any(out_dir.iterdir()):
                raise ConfigError(f"--onnx: {out_dir} exists and is not an ONNX export; choose another folder")
            old = out_dir.with_name(f".{out_dir.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            out_dir.rename(old)
            tmp.rename(out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
