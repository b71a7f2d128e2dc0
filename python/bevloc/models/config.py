"""The model's configuration (backbones, ground and aerial encoders, the whole model) and its
presets; ``bevloc.config`` (de)serialises it. Importing this module does not import torch."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ConfigError
from ..grid import GridSpec

__all__ = ["BACKBONES", "AerialConfig", "BackboneConfig", "GroundConfig", "ModelConfig"]

BACKBONES = (
    "resnet-small",
    "efficientnet-lite0",
    "resnet18",
    "resnet50",
    "resnet101",
    "dinov2_vits14",
    "dinov2_vitb14",
    "dinov2_vitl14",
    "dinov2_vitg14",
)


@dataclass(frozen=True)
class BackboneConfig:
    """Which image backbone, and how wide its output is."""

    name: str = "resnet-small"  #: one of BACKBONES
    out_channels: int = 64  #: channels of the output feature map (the paper: 64)
    weights_path: str | None = None  #: local state-dict file; None = random init (or the wheel's)
    pretrained: bool = True  #: efficientnet-lite0 only: use the wheel's ImageNet weights if present
    image_size: int = 224  #: DINOv2 only: the input size its position embedding is built for
    #: keep the pretrained trunk as loaded: its parameters get no gradient and its batch norms stay
    #: in eval mode; only the layer that maps its features to ``out_channels`` (and the rest of the
    #: model) learns. Meaningful with pretrained weights (``weights_path`` or the wheel's)
    freeze: bool = False

    def __post_init__(self) -> None:
        if self.name not in BACKBONES:
            raise ConfigError(f"BackboneConfig.name: unknown backbone {self.name!r}; choose one of {', '.join(BACKBONES)}")
        if self.out_channels < 1:
            raise ConfigError(f"BackboneConfig.out_channels: must be >= 1, got {self.out_channels}")


@dataclass(frozen=True)
class AerialConfig:
    """An aerial encoder. Paper: coarse DINOv2 (G best) + linear; fine ResNet-101 or DINOv2-B."""

    backbone: BackboneConfig = field(default_factory=lambda: BackboneConfig(name="dinov2_vitb14", out_channels=64))
    embedding_dim: int = 256  #: D, must equal the ground embedding's
    head_grid: int = 4  #: spatial cells kept by the embedding head
    chip_px: int = 112  #: chip side fed to the network (pixels after resizing)

    def __post_init__(self) -> None:
        if self.embedding_dim < 1 or self.head_grid < 1 or self.chip_px < 8:
            raise ConfigError(f"AerialConfig: embedding_dim, head_grid >= 1 and chip_px >= 8 required, got {self}")


@dataclass(frozen=True)
class GroundConfig:
    """The ground encoder. Defaults follow the paper: ResNet-101 layers 2-3 -> 64 channels."""

    backbone: BackboneConfig = field(default_factory=lambda: BackboneConfig(name="resnet101", out_channels=64))
    grid: GridSpec = field(default_factory=GridSpec)  #: the lifting voxel grid
    frames: int = 8  #: B, frames stacked into BEV_G
    min_depth: float = 0.0  #: m; shorter depths are ignored
    max_depth: float = 40.0  #: m; longer depths are ignored (stereo is unreliable beyond)
    bev_width: int = 64  #: channels of the BEV trunk's first stage
    bev_out: int = 128  #: channels out of the BEV trunk
    embedding_dim: int = 256  #: D of E_G
    head_grid: int = 4  #: spatial cells kept by the embedding head
    #: images are average-pooled by this integer factor before the backbone (1 = full resolution,
    #: the paper); depth and K stay at full resolution and the lifting samples the depth at the
    #: centre of each feature cell (stride = backbone stride x this factor)
    image_downsample: int = 1

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ConfigError(f"GroundConfig.frames: must be >= 1, got {self.frames}")
        if self.image_downsample < 1:
            raise ConfigError(f"GroundConfig.image_downsample: must be >= 1, got {self.image_downsample}")
        if not 0.0 <= self.min_depth < self.max_depth:
            raise ConfigError(f"GroundConfig: need 0 <= min_depth < max_depth, got {self.min_depth}, {self.max_depth}")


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
