"""The dense matcher (beyond the paper): learned features on both sides of the classical mode's
coloured BEV window, correlated over every (x, y, yaw) at once and trained with the negative
log-likelihood of the true pose in the softmax volume (as OrienterNet).

* **Ground side** (``FeatureNet`` over 4 channels): the window's mean colour (3, robot frame FLU,
  BEV layout of ``rust/src/lib.rs``) and its weight -> ``dim`` L2-normalised features per cell and
  a confidence; the template weight is ``a = weight * sigmoid(confidence)``, so the network learns
  which cells to trust.
* **Aerial side** (``FeatureNet`` over 3 channels): the map-aligned crop (axis 0 east, 1 north) at
  the BEV's cell size -> ``dim`` L2-normalised features per cell.
* **Score** (``score_volume``): the masked mean dot product of the template rotated by each yaw
  with the aerial features at each offset — the Rust ``dense_scan(normalize="dot")`` definition
  (``rust/src/scan/dense.rs``), computed here by FFT so that it is differentiable; the two agree
  to float rounding (tested). Online the Rust kernel computes it.
* **Likelihood**: ``softmax(score / temperature)`` over the whole volume, with the temperature a
  learned parameter, so the volume's spread is calibrated by the training loss itself.

Both inputs are standardised per channel over their valid cells first (as NCC centres and scales
them), so a global change of brightness or colour between the map's date and the ground's cannot
move a score; what remains to learn is the structure.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import torch
import torch.nn.functional as F
from torch import nn

from ..errors import ConfigError, ShapeError
from .dense_config import DENSE_KIND, DenseNetConfig, is_dense_checkpoint

__all__ = ["DenseNetConfig", "DenseMatcherNet", "FeatureNet", "rotate_templates", "score_volume", "DENSE_KIND",
           "save_dense", "load_dense", "is_dense_checkpoint", "export_dense_onnx"]

def _block(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def standardise(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``x`` [N x C x H x W] minus its per-channel mean over the cells of weight ``w`` [N x H x W]
    (in [0, 1]), over their standard deviation; 0 where ``w`` is 0."""
    w = w[:, None]
    n = w.sum(dim=(2, 3), keepdim=True).clamp_min(1e-6)
    mean = (x * w).sum(dim=(2, 3), keepdim=True) / n
    var = ((x - mean) ** 2 * w).sum(dim=(2, 3), keepdim=True) / n
    return torch.where(w > 0, (x - mean) / (var + 1e-4).sqrt(), torch.zeros_like(x))


class FeatureNet(nn.Module):
    """A small U-Net: full resolution, 1/2 and 1/4 (a receptive field of about 12 m at 0.6 m cells),
    fused back at full resolution -> [N x out x H x W]."""

    def __init__(self, c_in: int, width: int, out: int) -> None:
        super().__init__()
        self.full = nn.Sequential(_block(c_in, width), _block(width, width))
        self.mid = nn.Sequential(_block(width, 2 * width, 2), _block(2 * width, 2 * width))
        self.low = nn.Sequential(_block(2 * width, 2 * width, 2), _block(2 * width, 2 * width))
        self.fuse = nn.Sequential(nn.Conv2d(5 * width, width, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True),
                                  _block(width, width), nn.Conv2d(width, out, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.full(x)
        h = self.mid(f)
        q = self.low(h)
        size = f.shape[-2:]
        up = torch.cat([f, F.interpolate(h, size=size, mode="bilinear", align_corners=False),
                        F.interpolate(q, size=size, mode="bilinear", align_corners=False)], dim=1)
        return self.fuse(up)


class DenseMatcherNet(nn.Module):
    """The dense matcher's two networks and its temperature (module doc)."""

    name = "torch"  #: what runs it (as ``EmbeddingBackend.name``)
    kind = DENSE_KIND  #: what the localizer recognises a dense model by (``OnnxDenseNet`` has it too)

    def __init__(self, cfg: DenseNetConfig = DenseNetConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.ground = FeatureNet(4, cfg.width, cfg.dim + 1)
        self.aerial = FeatureNet(3, cfg.width, cfg.dim)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(cfg.temperature)))

    @property
    def temperature(self) -> float:
        return float(self.log_temperature.detach().exp())

    def ground_features(self, colour: torch.Tensor, weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """colour [N x 3 x h x w] in [0, 1], weight [N x h x w] in [0, 1] -> (features [N x D x h x w],
        L2-normalised, 0 where the weight is 0; template weight a [N x h x w])."""
        if colour.ndim != 4 or colour.shape[1] != 3 or tuple(weight.shape) != (colour.shape[0], *colour.shape[2:]):
            raise ShapeError(f"colour (N, 3, h, w) and weight (N, h, w) expected, got {tuple(colour.shape)}, {tuple(weight.shape)}")
        x = torch.cat([standardise(colour, weight), weight[:, None]], dim=1)
        out = self.ground(x)
        keep = (weight > 0)[:, None]
        feats = torch.where(keep, F.normalize(out[:, :-1], dim=1), torch.zeros_like(out[:, :-1]))
        return feats, weight * torch.sigmoid(out[:, -1])

    def aerial_features(self, aerial: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """aerial [N x 3 x H x W] in [0, 1], valid [N x H x W] -> features [N x D x H x W], L2-normalised."""
        if aerial.ndim != 4 or aerial.shape[1] != 3 or tuple(valid.shape) != (aerial.shape[0], *aerial.shape[2:]):
            raise ShapeError(f"aerial (N, 3, H, W) and valid (N, H, W) expected, got {tuple(aerial.shape)}, {tuple(valid.shape)}")
        return F.normalize(self.aerial(standardise(aerial, valid.to(aerial.dtype))), dim=1)

    def volume(self, colour, weight, aerial, valid, yaws) -> torch.Tensor:
        """Scores [N x R x U x V] of the window against the crop at ``yaws`` [N x R] (rad)."""
        t, a = self.ground_features(colour, weight)
        x = self.aerial_features(aerial, valid)
        return score_volume(t, a, x, valid.to(x.dtype), yaws, self.cfg.min_overlap)

    def features(self, colour, weight, target, target_mask):
        """numpy in and out, for the matcher: colour (3, h, w), weight (h, w), target (3, H, W) and
        target_mask (H, W) float32 -> (template features (D, h, w), template weight (h, w), target
        features (D, H, W)) float32 (``OnnxDenseNet.features`` is the same without torch)."""
        import numpy as np

        with torch.inference_mode():
            t, a = self.ground_features(torch.from_numpy(colour)[None], torch.from_numpy(weight)[None])
            x = self.aerial_features(torch.from_numpy(target)[None], torch.from_numpy(target_mask)[None])
        f = lambda z: np.ascontiguousarray(z[0].numpy(), dtype=np.float32)  # noqa: E731
        return f(t), f(a), f(x)


def rotate_templates(t: torch.Tensor, a: torch.Tensor, yaws: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The weighted template ``a t`` [N x D x S x S] and its weight ``a`` [N x S x S] rotated CCW by
    each of ``yaws`` [N x R] about the canvas centre ``(S - 1) / 2`` (bilinear, zero outside):
    ``out[c + d] = in[c + R(-yaw) d]`` in (axis 0, axis 1) coordinates, as ``rust/src/scan/rotate.rs``.
    Returns ([N x R x D x S x S], [N x R x S x S])."""
    n, d, s, s2 = t.shape
    if s != s2:
        raise ShapeError(f"template: expected a square canvas, got {s} x {s2}")
    r = yaws.shape[1]
    ctr = (s - 1) / 2.0
    idx = torch.arange(s, dtype=yaws.dtype, device=t.device) - ctr
    di, dj = torch.meshgrid(idx, idx, indexing="ij")
    c, sn = torch.cos(yaws)[..., None, None], torch.sin(yaws)[..., None, None]
    si = ctr + c * di + sn * dj  # source axis-0 index
    sj = ctr - sn * di + c * dj  # source axis-1 index
    grid = torch.stack([2 * sj / (s - 1) - 1, 2 * si / (s - 1) - 1], dim=-1).to(t.dtype)  # (x = axis 1, y = axis 0)
    src = torch.cat([t * a[:, None], a[:, None]], dim=1)  # [N x (D+1) x S x S]
    src = src[:, None].expand(n, r, d + 1, s, s).reshape(n * r, d + 1, s, s)
    out = F.grid_sample(src, grid.reshape(n * r, s, s, 2), mode="bilinear", padding_mode="zeros", align_corners=True)
    out = out.reshape(n, r, d + 1, s, s)
    return out[:, :, :d], out[:, :, d]


def score_volume(t: torch.Tensor, a: torch.Tensor, x: torch.Tensor, m: torch.Tensor, yaws: torch.Tensor,
                 min_overlap: float = 0.5) -> torch.Tensor:
    """The masked mean dot product of template features ``t`` [N x D x S x S] with weight ``a``
    [N x S x S], rotated by ``yaws`` [N x R], against target features ``x`` [N x D x H x W] with
    mask ``m`` [N x H x W], at every offset with the canvas inside the target: [N x R x U x V],
    ``U = H - S + 1``; entry ``[n, r, u, v]`` puts the canvas centre on target index
    ``(u + (S-1)/2, v + (S-1)/2)``. ``-inf`` where the overlap ``sum_p a_p m_{p+(u,v)}`` is below
    ``min_overlap`` of the rotated template's weight (``rust/src/scan/dense.rs``, ``Dot``)."""
    at, ar = rotate_templates(t, a, yaws)
    n, r, d, s, _ = at.shape
    h, w = x.shape[-2:]
    if h < s or w < s:
        raise ShapeError(f"target {h} x {w} smaller than the template canvas {s}")
    u, v = h - s + 1, w - s + 1
    fx = torch.fft.rfft2(x * m[:, None], s=(h, w))  # [N x D x H x W']
    fm = torch.fft.rfft2(m, s=(h, w))  # [N x H x W']
    ft = torch.fft.rfft2(at, s=(h, w))  # [N x R x D x H x W']
    fa = torch.fft.rfft2(ar, s=(h, w))  # [N x R x H x W']
    num = torch.fft.irfft2((fx[:, None] * ft.conj()).sum(dim=2), s=(h, w))[..., :u, :v]
    den = torch.fft.irfft2(fm[:, None] * fa.conj(), s=(h, w))[..., :u, :v]
    total = ar.sum(dim=(2, 3))[..., None, None]
    ok = den >= min_overlap * total * (1 - 1e-4)
    score = num / den.clamp_min(1e-9)
    return torch.where(ok, score, torch.full_like(score, -math.inf))


# -- checkpoints --------------------------------------------------------------------------------
def save_dense(path, net: DenseMatcherNet, extra: dict | None = None):
    """Write ``net`` to ``path`` (safetensors; metadata ``bevloc`` = ``{"format": DENSE_KIND,
    "config": DenseNetConfig, "extra": extra}``) atomically; returns the path."""
    import json
    from pathlib import Path

    from safetensors.torch import save_file

    import os

    from .._atomic import _umask, atomic_path

    path = Path(path)
    header = {"format": DENSE_KIND, "config": asdict(net.cfg), "extra": extra or {}}
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in net.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"bevloc": json.dumps(header, default=float)})
        os.chmod(tmp, 0o666 & ~_umask())  # save_file recreates the file: an ordinary file's permissions
    return path


def load_dense(path) -> tuple[DenseMatcherNet, dict]:
    """(the network in eval mode, the checkpoint's ``extra``) of a ``save_dense`` file;
    ``CheckpointError`` naming the problem otherwise."""
    import json
    from pathlib import Path

    from safetensors import safe_open
    from safetensors.torch import load_file

    from ..errors import CheckpointError

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"dense checkpoint: no such file {path}")
    try:
        with safe_open(str(path), framework="numpy") as f:
            header = json.loads((f.metadata() or {})["bevloc"])
        tensors = load_file(str(path))
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"dense checkpoint: cannot read {path}: {e}") from e
    if header.get("format") != DENSE_KIND:
        raise CheckpointError(f"dense checkpoint: {path} is not a dense-matcher checkpoint (format {header.get('format')!r}, expected {DENSE_KIND!r})")
    try:
        net = DenseMatcherNet(DenseNetConfig(**header["config"]))
        net.load_state_dict(tensors)
    except (TypeError, RuntimeError, ConfigError) as e:
        raise CheckpointError(f"dense checkpoint: {path} does not fit this bevloc's dense network: {e}") from e
    return net.eval(), dict(header.get("extra") or {})


class _Graph(nn.Module):
    """One of ``net``'s two networks (``method``: "ground_features" or "aerial_features") as a
    module of its own, for ``torch.onnx.export``."""

    def __init__(self, net: DenseMatcherNet, method: str) -> None:
        super().__init__()
        self.net = net
        self.method = method

    def forward(self, image: torch.Tensor, mask: torch.Tensor):
        return getattr(self.net, self.method)(image, mask)


def export_dense_onnx(net: DenseMatcherNet, out_dir, opset: int = 18):
    """Write ``net``'s two networks as ONNX graphs (``ground.onnx``: colour, weight -> features,
    template weight; ``aerial.onnx``: aerial, valid -> features; any batch and size) and a
    ``manifest.json`` (``DENSE_KIND``, the config, the learned temperature) to ``out_dir``,
    replacing it atomically: what ``bevloc.backends.dense_onnx.OnnxDenseNet`` runs without torch."""
    import json
    import os
    import shutil
    import tempfile
    from pathlib import Path

    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        net = net.eval()
        axes = {0: "batch", 2: "height", 3: "width"}
        plane = {0: "batch", 1: "height", 2: "width"}
        with torch.no_grad():
            torch.onnx.export(_Graph(net, "ground_features").eval(), (torch.rand(1, 3, 53, 53), torch.rand(1, 53, 53)), str(tmp / "ground.onnx"),
                              input_names=["colour", "weight"], output_names=["features", "template_weight"],
                              dynamic_axes={"colour": axes, "weight": plane, "features": axes, "template_weight": plane},
                              opset_version=opset, dynamo=False, do_constant_folding=True)
            torch.onnx.export(_Graph(net, "aerial_features").eval(), (torch.rand(1, 3, 81, 81), torch.ones(1, 81, 81)), str(tmp / "aerial.onnx"),
                              input_names=["aerial", "valid"], output_names=["features"],
                              dynamic_axes={"aerial": axes, "valid": plane, "features": axes},
                              opset_version=opset, dynamo=False, do_constant_folding=True)
        manifest = {"format": DENSE_KIND, "config": asdict(net.cfg), "temperature": net.temperature,
                    "graphs": {"ground": "ground.onnx", "aerial": "aerial.onnx"}}
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        for f in tmp.iterdir():
            os.chmod(f, 0o644)
        os.chmod(tmp, 0o755)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
