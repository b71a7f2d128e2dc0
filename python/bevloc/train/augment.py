"""Photometric augmentation of training samples (beyond the paper).

The ground camera and the aerial imagery never agree on colour: another sensor, another season,
another time of day (``../shared/data`` holds ten years of one place), and a user's bag is neither.
Each sample draws one jitter for its ground frames (all frames of the window alike, as one camera)
and an independent one for its aerial side (the crop's cells and every fine chip alike, so that
positives and negatives differ only in content). A jitter is, in order, a brightness gain, a
contrast gain about the image's mean grey, a saturation gain about each pixel's grey, and a hue
rotation (a rotation of the chroma plane of YIQ). ``AugmentConfig()`` is off (the shipped model's
recipe had none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import ConfigError

__all__ = ["AugmentConfig", "Jitter", "draw_jitter", "apply_jitter"]

_RGB2YIQ = np.array([[0.299, 0.587, 0.114], [0.595716, -0.274453, -0.321263], [0.211456, -0.522591, 0.311135]])
_YIQ2RGB = np.linalg.inv(_RGB2YIQ)
_GREY = _RGB2YIQ[0]


@dataclass(frozen=True)
class AugmentConfig:
    """Jitter strengths: each gain is drawn uniformly in ``[1 - s, 1 + s]``, the hue in ``+-hue_deg``."""

    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    hue_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ConfigError(f"AugmentConfig.{name}: must be in [0, 1), got {v}")
        if not 0.0 <= self.hue_deg <= 180.0:
            raise ConfigError(f"AugmentConfig.hue_deg: must be in [0, 180], got {self.hue_deg}")

    @property
    def enabled(self) -> bool:
        return any((self.brightness, self.contrast, self.saturation, self.hue_deg))


@dataclass(frozen=True)
class Jitter:
    """One drawn jitter."""

    brightness: float = 1.0
    contrast: float = 1.0
    saturation: float = 1.0
    hue: float = 0.0  #: rad

    def colour_matrix(self) -> np.ndarray:
        """(3, 3) the saturation gain and hue rotation as one linear map of RGB."""
        c, s = math.cos(self.hue), math.sin(self.hue)
        yiq = np.array([[1.0, 0.0, 0.0], [0.0, c * self.saturation, -s * self.saturation], [0.0, s * self.saturation, c * self.saturation]])
        return _YIQ2RGB @ yiq @ _RGB2YIQ


def draw_jitter(cfg: AugmentConfig, rng: np.random.Generator) -> Jitter:
    """A jitter from ``cfg``'s ranges (identity when ``cfg`` is off; the RNG is then untouched)."""
    if not cfg.enabled:
        return Jitter()
    u = rng.uniform(-1.0, 1.0, 4)
    return Jitter(1.0 + cfg.brightness * u[0], 1.0 + cfg.contrast * u[1], 1.0 + cfg.saturation * u[2], math.radians(cfg.hue_deg) * u[3])


def apply_jitter(images: torch.Tensor, jitter: Jitter, channels_last: bool) -> torch.Tensor:
    """``images`` (..., H, W, 3) when ``channels_last`` else (..., 3, H, W), float in [0, 1] or
    uint8 in [0, 255] -> the same shape and dtype, jittered and clipped. Every image of the batch
    gets the same jitter; the contrast pivot is each image's own mean grey."""
    if jitter == Jitter():
        return images
    scale = 255.0 if images.dtype == torch.uint8 else 1.0
    x = images.to(torch.float32) / scale
    if not channels_last:
        x = x.movedim(-3, -1)
    m = torch.from_numpy((jitter.colour_matrix() * jitter.brightness).T.astype(np.float32))
    x = x @ m
    grey = (x @ torch.from_numpy(_GREY.astype(np.float32))).mean(dim=(-2, -1), keepdim=True)[..., None]
    x = (grey + jitter.contrast * (x - grey)).clamp(0.0, 1.0)
    if not channels_last:
        x = x.movedim(-1, -3)
    if images.dtype == torch.uint8:
        return (x * 255.0).round().to(torch.uint8)
    return x.to(images.dtype)
