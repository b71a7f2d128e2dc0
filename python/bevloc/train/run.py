"""Setting up a training run over a ``bevloc synth`` folder: configs, datasets, loaders, DDP.

A run's configuration is one ``RunConfig`` (model, training, samples, miners, losses, validation).
It is built from a preset, then a YAML/JSON file of partial overrides (the same nesting, e.g.
``{"train": {"lr_ground": 1e-4}, "model": {"ground": {"frames": 2}}}``), and written to
``RUN_DIR/config.json``; ``--resume`` reads it back so the resumed run is the same run.

Sample geometry (the paper: "the size of the BEV local map and the size of the grid cell are the
same"): unless the ``sample`` section sets them, a coarse cell is the ground BEV's footprint in map
pixels and the local crop is ``cells_per_axis`` cells across; ``window`` is the ground encoder's
frame count. Fine chips follow ``samples.chip_geometry``.

Several ``bevloc synth`` folders (synthetic and real-orthophoto worlds together) train as one
pool (``bevloc.data.PooledDataset``; ``train.balance_dirs`` gives each folder an equal share of an
epoch); each folder's validation split is validated on its own, its metrics prefixed with the
folder's name (``real/recall@1``).

Under ``torchrun`` (``WORLD_SIZE`` set) the process group is initialised here (gloo on CPU, nccl on
CUDA, one GPU per ``LOCAL_RANK``) and each epoch's batches come from a ``DistributedSampler``
(``set_epoch`` per epoch); without it, a ``RandomSampler`` seeded from (seed, epoch).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler

from .._atomic import write_text_atomic
from ..config import from_dict, merge_overrides, to_dict
from ..data import PooledDataset, SampleConfig, SynthDataset
from ..errors import ConfigError
from ..losses import LossConfig
from ..mining import MiningConfig
from ..models.config import ModelConfig
from ..models.model import BEVLocModel
from .augment import AugmentConfig
from .config import TrainConfig
from .loop import Trainer, TrainResult, run_checkpoint
from .objective import BEVLocObjective
from .samples import TrainSamples, collate
from .validate import ValidationConfig, validate

__all__ = ["RunConfig", "build_config", "write_config", "setup_distributed", "load_samples", "make_trainer", "train"]


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run is made of."""

    model: ModelConfig = field(default_factory=ModelConfig.small)  #: the networks (the shipped small one)
    train: TrainConfig = field(default_factory=TrainConfig)  #: optimisation and bookkeeping
    sample: dict[str, int] = field(default_factory=dict)  #: SampleConfig overrides (see the module doc)
    cells_per_axis: int = 5  #: local crop side in coarse cells when the sample section leaves it open
    mining: MiningConfig = field(default_factory=MiningConfig)  #: offsets / rotations / coarse share
    augment: AugmentConfig = field(default_factory=AugmentConfig)  #: photometric jitter of the samples (off by default)
    losses: LossConfig = field(default_factory=LossConfig)  #: the paper's margins
    validation: ValidationConfig = field(default_factory=ValidationConfig)  #: the validation pass

    def sample_config(self, map_resolution: float) -> SampleConfig:
        """The SampleConfig of this run for a map of ``map_resolution`` m/px."""
        g = self.model.ground.grid
        cell = max(1, round(max(g.shape[0] * g.voxel_size[0], g.shape[1] * g.voxel_size[1]) / map_resolution))
        base = {"window": self.model.ground.frames, "cell_size": cell, "crop_size": self.cells_per_axis * cell, "chip_size": cell}
        unknown = set(self.sample) - set(SampleConfig.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"sample: unknown field(s) {sorted(unknown)}; known: {sorted(SampleConfig.__dataclass_fields__)}")
        return SampleConfig(**{**base, **self.sample})


def build_config(preset: str = "small", overrides: dict[str, Any] | None = None) -> RunConfig:
    """A RunConfig from a preset (``small`` = ModelConfig.small(), ``paper`` = ModelConfig())
    and nested partial overrides."""
    if preset not in ("small", "paper"):
        raise ConfigError(f"preset: expected 'small' or 'paper', got {preset!r}")
    base = RunConfig(model=ModelConfig.small() if preset == "small" else ModelConfig())
    return from_dict(RunConfig, merge_overrides(to_dict(base), overrides or {}), "config") if overrides else base


def write_config(cfg: RunConfig, path: Path) -> None:
    """``cfg`` as JSON, atomically."""
    write_text_atomic(path, json.dumps(to_dict(cfg), indent=2))


def setup_distributed(device: str) -> tuple[int, int, str]:
    """(rank, world size, device) — initialises the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, device
    if not dist.is_initialized():
        dist.init_process_group("gloo" if device == "cpu" else "nccl")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device != "cpu":
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    else:
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // world))
    return dist.get_rank(), world, device


def _dirs(roots: str | Path | Sequence[str | Path]) -> list[Path]:
    out = [Path(roots)] if isinstance(roots, (str, Path)) else [Path(r) for r in roots]
    if not out:
        raise ConfigError("DATA_DIR: expected at least one `bevloc synth` folder")
    return out


def _split(root: Path, split: str, cfg: RunConfig):
    doc = json.loads((root / "splits.json").read_text()) if (root / "splits.json").is_file() else {}
    res = doc.get("world", {}).get("map", {}).get("resolution", doc.get("map_resolution"))  # real-orthophoto folders: one for all places
    if res is None:
        raise ConfigError(f"{root}: splits.json names no map resolution (not a `bevloc synth` folder)")
    return SynthDataset(root, split, config=cfg.sample_config(float(res)))


def load_samples(roots: str | Path | Sequence[str | Path], split: str, cfg: RunConfig) -> TrainSamples:
    """The training samples of one split (``train``, ``val``) of one or several ``bevloc synth``
    folders under ``cfg``, pooled (``train.balance_dirs`` on the train split); photometric
    augmentation on the train split only."""
    dirs = _dirs(roots)
    bases = [_split(r, split, cfg) for r in dirs]
    base = bases[0] if len(bases) == 1 else PooledDataset(bases, balance=cfg.train.balance_dirs and split == "train")
    augment = cfg.augment if split == "train" else AugmentConfig()  # validation and calibration see the data as it is
    return TrainSamples(base, cfg.model, cfg.mining, seed=cfg.train.seed, augment=augment)


def _names(dirs: list[Path]) -> list[str]:
    """A distinct label per folder: its name, or more of its path where two names collide."""
    names = [d.name or str(d) for d in dirs]
    return names if len(set(names)) == len(names) else [str(d) for d in dirs]


def make_trainer(data_dir: str | Path | Sequence[str | Path], run_dir: str | Path, cfg: RunConfig,
                 progress: bool = True) -> tuple[Trainer, Callable[[BEVLocModel], dict[str, float]] | None]:
    """The Trainer of a run (model seeded from ``cfg.train.seed``) over one or several folders, and
    its validation function (None when no folder has a validation split)."""
    dirs = _dirs(data_dir)
    rank, world, device = setup_distributed(cfg.train.device)
    tc = replace(cfg.train, device=device)
    train_set = load_samples(dirs, "train", cfg)
    if len(train_set) < tc.batch_size * world:
        raise ConfigError(f"train split: {len(train_set)} windows, fewer than batch_size {tc.batch_size} x {world} process(es)")
    val_sets: dict[str, TrainSamples] = {}
    for name, root in zip(_names(dirs), dirs):
        try:
            val_sets[name] = load_samples(root, "val", cfg)
        except ConfigError:
            pass

    def make_loader(epoch: int) -> DataLoader:
        train_set.set_epoch(epoch)
        if world > 1:
            sampler: Any = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=tc.seed, drop_last=True)
            sampler.set_epoch(epoch)
        else:
            sampler = RandomSampler(train_set, generator=torch.Generator().manual_seed(tc.seed * 1_000_003 + epoch))
        return DataLoader(train_set, batch_size=tc.batch_size, sampler=sampler, num_workers=tc.num_workers,
                          collate_fn=collate, drop_last=True, pin_memory=device != "cpu")

    vcfg = replace(cfg.validation, max_queries=tc.val_queries)

    def run_validation(model: BEVLocModel) -> dict[str, float]:
        if len(dirs) == 1:
            return validate(model, next(iter(val_sets.values())), vcfg, device)
        return {f"{name}/{k}": v for name, vs in val_sets.items() for k, v in validate(model, vs, vcfg, device).items()}

    torch.manual_seed(tc.seed)
    model = BEVLocModel(cfg.model)
    if tc.init_from:
        model.load_state_dict(BEVLocModel.from_checkpoint(tc.init_from, expected=cfg.model).state_dict())
    validation = run_validation if val_sets else None
    trainer = Trainer(tc, model, run_dir, make_loader, BEVLocObjective(tc, cfg.losses, cfg.mining), validation, progress=progress)
    return trainer, validation


def train(data_dir: str | Path | Sequence[str | Path], run_dir: str | Path, cfg: RunConfig, resume: bool = False,
          progress: bool = True) -> TrainResult:
    """Train (or, with ``resume``, continue) a run over one or several folders; rank 0 writes ``config.json``, ``log.csv``,
    ``validation.jsonl`` and ``checkpoint.safetensors`` into ``run_dir``."""
    run_dir = Path(run_dir)
    if not resume and run_checkpoint(run_dir).is_file():
        raise ConfigError(f"--out: {run_dir} already holds a checkpoint; pass --resume to continue it or choose another folder")
    trainer, validation = make_trainer(data_dir, run_dir, cfg, progress)
    resumed = resume and trainer.resume()
    if trainer.step == 0 and validation is not None and (not dist.is_initialized() or dist.get_rank() == 0):
        run_dir.mkdir(parents=True, exist_ok=True)
        init = validation(trainer.model)
        with (run_dir / "validation.jsonl").open("a") as f:  # the untrained model, for comparison
            f.write(json.dumps({"step": 0, **init}) + "\n")
    if not dist.is_initialized() or dist.get_rank() == 0:
        write_config(cfg, run_dir / "config.json")
    if resumed is False and resume and progress:
        print(f"no checkpoint in {run_dir}: starting a new run")
    return trainer.run()
