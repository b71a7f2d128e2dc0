"""Training samples: a ``BagMapDataset`` window plus the fine-loss chips, cut in the workers.

On top of the dataset's dict (frames, odometry, ground truth, crop, coarse cells, positive cell)
each sample carries, all cut by ``bevloc.maps.tiling.extract_chips`` (Rust) in the DataLoader
workers:

* ``offset_chips`` [n_off x 3 x S x S]: robot-aligned chips at the true heading whose centres are
  moved by ``mining.sample_offsets`` (area-uniform in the disk of radius sqrt(2) tau_d; plus
  ``mining.far_offsets`` negatives out to ``far_radius_m``), with
  ``offset_labels`` [n_off] (1 inside tau_d) and ``offset_dist_px`` [n_off] (the offset's physical
  length in *map* pixels, for the Gaussian weight with sigma_o = 64 px);
* ``rot_chips`` [n_rot x 3 x S x S]: chips at the true position rotated by ``rot_delta`` [n_rot]
  rad (``mining.sample_rotations``) from the true heading;
* ``batch_chips`` [B x 3 x S x S] and ``batch_xy`` [B x 2] (m, map CRS): the chip at every window
  frame's ground-truth pose and that position (the within-batch loss).

Chip geometry: ``bevloc.matching.chips``.

Determinism: each sample's RNG is ``numpy.random.default_rng((seed, epoch, index))``, so a sample
depends only on those three numbers, not on the worker, the process or what came before — a
resumed run sees identical samples. Call ``set_epoch`` before building each epoch's loader.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from ..data import BagMapDataset
from ..matching import chips as _chips
from ..matching.chips import ChipGeometry, chip_geometry
from ..errors import ConfigError, OutOfBoundsError
from ..mining import MiningConfig, sample_far_offsets, sample_offsets, sample_rotations
from ..models.config import ModelConfig
from .augment import AugmentConfig, apply_jitter, draw_jitter

__all__ = ["ChipGeometry", "TrainSamples", "batch_to", "chip_geometry", "collate", "cut_chips", "to_chw"]


def cut_chips(aerial_map, geometry: ChipGeometry, xy: np.ndarray, yaws: np.ndarray, size_px: int | None = None) -> torch.Tensor:
    """``bevloc.matching.chips.cut_chips`` as a tensor [N x 3 x size x size] float32 in [0, 1]."""
    return torch.from_numpy(_chips.cut_chips(aerial_map, geometry, xy, yaws, size_px))


def to_chw(images: np.ndarray, scale: float) -> torch.Tensor:
    """(N, S, S, C) map samples -> (N, 3, S, S) float32 tensor in [0, 1] (first three channels)."""
    return torch.from_numpy(_chips.to_chw(images, scale))


@dataclass
class TrainSamples(Dataset):
    """``base`` samples extended with the fine-loss chips (see the module docstring)."""

    base: BagMapDataset  #: the windows (frames, GT, crop, cells)
    model_cfg: ModelConfig  #: fixes the chip geometry and the window length
    mining: MiningConfig = field(default_factory=MiningConfig)  #: offsets / rotations per sample
    seed: int = 0  #: with the epoch and the index, seeds every sample's RNG
    epoch: int = 0  #: set with ``set_epoch`` before each epoch's loader is built
    augment: AugmentConfig = field(default_factory=AugmentConfig)  #: photometric jitter (``augment`` module; off by default)

    def __post_init__(self) -> None:
        window, frames = self.base.config.window, self.model_cfg.ground.frames
        if window != frames:
            raise ConfigError(f"SampleConfig.window: expected {frames} (GroundConfig.frames), got {window}")
        self.geometry = chip_geometry(self.model_cfg)
        self.map = self.base.map
        self.scale = 1.0 / 255.0 if self.map.dtype == np.uint8 else 1.0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.base)

    def rng(self, index: int) -> np.random.Generator:
        """The RNG of sample ``index`` in the current epoch."""
        return np.random.default_rng((self.seed, self.epoch, int(index)))

    def map_of(self, index: int):
        """The aerial map of sample ``index`` (a pooled multi-place base has one per place)."""
        return self.base.map_of(index) if hasattr(self.base, "map_of") else self.map

    def chips(self, xy: np.ndarray, yaws: np.ndarray, aerial_map=None) -> torch.Tensor:
        """Fine chips for robot poses xy [N x 2] m, yaws [N] rad -> [N x 3 x S x S] in [0, 1]."""
        return cut_chips(self.map if aerial_map is None else aerial_map, self.geometry, xy, yaws)

    def _offsets(self, rng: np.random.Generator, xy: np.ndarray, aerial_map=None) -> tuple[np.ndarray, np.ndarray]:
        m = self.map if aerial_map is None else aerial_map
        mc = self.mining
        off, labels = sample_offsets(mc.n_offsets, mc.tau_d_m, rng)
        if mc.far_offsets:
            off = np.concatenate([off, sample_far_offsets(mc.far_offsets, math.sqrt(2.0) * mc.tau_d_m, mc.far_radius_m, rng)])
            labels = np.concatenate([labels, np.zeros(mc.far_offsets, bool)])
        inside = m.contains(xy[None] + off)
        off[~inside] *= -1.0  # near the map edge: the mirrored offset (same length and label)
        if not m.contains(xy[None] + off).all():
            raise OutOfBoundsError(f"ground truth ({xy[0]:.3f}, {xy[1]:.3f}) m is within tau_d of the map edge: {m.describe_bounds()}")
        return off, labels

    def __getitem__(self, index: int) -> dict[str, Any]:
        rng = self.rng(index)
        amap = self.map_of(index)
        cell_m = self.base.config.cell_size * amap.resolution
        jitter = rng.uniform(-1.0, 1.0, 2) * self.mining.crop_jitter * cell_m
        sample = self.base.sample(index, crop_offset=(float(jitter[0]), float(jitter[1])))
        gt = sample["gt"].numpy()
        xy, yaw = gt[-1, :2], float(gt[-1, 2])
        off, labels = self._offsets(rng, xy, amap)
        delta = sample_rotations(self.mining.n_rot, self.mining.max_rot_deg, rng)
        sample["cells"] = to_chw(sample["cells"].numpy(), self.scale)
        sample["offset_chips"] = self.chips(xy[None] + off, np.full(len(off), yaw), amap)
        sample["offset_labels"] = torch.from_numpy(labels.astype(np.float32))
        sample["offset_dist_px"] = torch.from_numpy((np.linalg.norm(off, axis=1) / amap.resolution).astype(np.float32))
        sample["rot_chips"] = self.chips(np.repeat(xy[None], len(delta), axis=0), yaw + delta, amap)
        sample["rot_delta"] = torch.from_numpy(delta.astype(np.float32))
        sample["batch_chips"] = self.chips(gt[:, :2], gt[:, 2], amap)
        sample["batch_xy"] = torch.from_numpy(gt[:, :2].copy())
        sample["cell_size_m"] = torch.tensor(self.base.config.cell_size * amap.resolution)
        sample["index"] = torch.tensor(int(index))
        del sample["crop"], sample["crop_valid"], sample["chip"], sample["chip_valid"]  # unused by the losses
        if self.augment.enabled:  # drawn last, so the geometry a sample has does not depend on it
            sample["rgb"] = apply_jitter(sample["rgb"], draw_jitter(self.augment, rng), channels_last=True)
            aerial = draw_jitter(self.augment, rng)
            for k in ("cells", "offset_chips", "rot_chips", "batch_chips"):
                sample[k] = apply_jitter(sample[k], aerial, channels_last=False)
        return sample


def collate(samples: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """Stack samples into a batch; ground images become float [0, 1] (N x B x 3 x H x W)."""
    if not samples:
        raise ConfigError("collate: expected at least one sample")
    batch = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
    rgb = batch.pop("rgb")
    batch["images"] = rgb.permute(0, 1, 4, 2, 3).to(torch.float32) / 255.0 if rgb.dtype == torch.uint8 else rgb.permute(0, 1, 4, 2, 3).float()
    return batch


def batch_to(batch: dict[str, torch.Tensor], device: torch.device | str) -> dict[str, torch.Tensor]:
    """Every tensor of a batch on ``device`` (non-blocking where pinned)."""
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}

