"""The whole model's configuration, its presets, and (de)serialisation to plain dicts."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from .aerial import AerialConfig
from .backbones import BackboneConfig
from .ground import GroundConfig

__all__ = ["ModelConfig", "to_dict", "from_dict", "diff_configs"]


@dataclass(frozen=True)
class ModelConfig:
    """Ground encoder + aerial coarse (AeroBEV) + aerial fine (AeroBEVFine).

    The defaults are the paper's networks (ResNet-101 ground, DINOv2-B aerial; far too heavy to
    train on a CPU); ``ModelConfig.small()`` is the CPU-trainable default the package ships.
    """

    ground: GroundConfig = field(default_factory=GroundConfig)
    coarse: AerialConfig = field(default_factory=AerialConfig)
    fine: AerialConfig = field(default_factory=lambda: AerialConfig(backbone=BackboneConfig(name="resnet101", out_channels=64)))

    def __post_init__(self) -> None:
        d = self.ground.embedding_dim
        if self.coarse.embedding_dim != d or self.fine.embedding_dim != d:
            raise ConfigError(
                f"ModelConfig: embedding_dim must agree (ground {d}, coarse {self.coarse.embedding_dim}, fine {self.fine.embedding_dim})"
            )

    @classmethod
    def small(cls) -> ModelConfig:
        """The CPU-friendly configuration: ResNet-small backbones with 32 channels, ground images
        pooled 2x before the backbone (feature stride 16 on the full image), 4-frame windows on
        the paper's grid, 128-d embeddings, 64-pixel aerial chips."""
        bb = BackboneConfig(name="resnet-small", out_channels=32)
        return cls(
            ground=GroundConfig(backbone=bb, frames=4, bev_width=32, bev_out=64, embedding_dim=128, image_downsample=2),
            coarse=AerialConfig(backbone=bb, embedding_dim=128, chip_px=64),
            fine=AerialConfig(backbone=bb, embedding_dim=128, chip_px=64),
        )


def to_dict(obj: Any) -> Any:
    """A nested dataclass as plain dicts/lists (JSON-compatible)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def from_dict(cls: type, data: dict[str, Any], path: str = "") -> Any:
    """Rebuild dataclass ``cls`` from ``to_dict`` output; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or cls.__name__}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{path or cls.__name__}: unknown field(s) {sorted(unknown)}; known: {sorted(names)}")
    kwargs = {}
    for name, value in data.items():
        t = hints[name]
        sub = f"{path}.{name}" if path else name
        if dataclasses.is_dataclass(t):
            kwargs[name] = from_dict(t, value, sub)
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def diff_configs(a: Any, b: Any, path: str = "") -> list[str]:
    """Dotted names of the fields where two (dict-form) configs differ, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += diff_configs(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        return out
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]
