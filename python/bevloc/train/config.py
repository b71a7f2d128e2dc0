"""Training configuration (the paper's public-code learning rates as defaults)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError

__all__ = ["TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and bookkeeping of a training run."""

    steps: int = 2000  #: optimizer steps in total
    batch_size: int = 4  #: windows per step (per process under DDP)
    lr_ground: float = 2.5e-4  #: ground encoder learning rate (paper code)
    lr_coarse: float = 5e-4  #: aerial coarse encoder learning rate (paper code)
    lr_fine: float = 1e-4  #: aerial fine encoder learning rate (paper code)
    weight_decay: float = 1e-4  #: AdamW decoupled weight decay
    warmup_steps: int = 100  #: linear warm-up, then cosine decay to 5 % of the rates
    grad_clip: float = 5.0  #: max global gradient norm (0 = off)
    w_coarse: float = 1.0  #: weight of the coarse loss
    w_offset: float = 1.0  #: weight of the fine offset loss
    w_rotation: float = 1.0  #: weight of the fine rotation loss
    w_batch: float = 0.5  #: weight of the within-batch loss
    num_workers: int = 2  #: DataLoader workers
    seed: int = 0  #: seeds model init, sampling and augmentation
    log_every: int = 10  #: steps between log rows
    checkpoint_every: int = 100  #: steps between checkpoints
    val_every: int = 500  #: steps between validations (and at the end)
    val_queries: int = 200  #: validation windows per evaluation
    device: str = "cpu"  #: "cpu", "cuda" or "cuda:N"
    #: a model checkpoint (``bevloc export`` output or a run's checkpoint.safetensors) whose weights start
    #: the run (fine-tuning); its model config must equal this run's. None: random initialisation
    init_from: str | None = None
    #: with several DATA_DIRs: repeat the windows of the smaller folders so that each folder gets an
    #: equal share of an epoch (False: each in proportion to its windows)
    balance_dirs: bool = True

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "log_every", "checkpoint_every", "val_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"TrainConfig.{name}: must be >= 1, got {getattr(self, name)}")
        for name in ("lr_ground", "lr_coarse", "lr_fine"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"TrainConfig.{name}: must be > 0, got {getattr(self, name)}")
        if self.num_workers < 0:
            raise ConfigError(f"TrainConfig.num_workers: must be >= 0, got {self.num_workers}")
