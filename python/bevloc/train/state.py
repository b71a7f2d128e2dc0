"""Exact resume: RNG states, optimiser/scheduler state and the atomic training checkpoint."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..models.checkpoint import load_checkpoint, save_checkpoint
from ..config import to_dict
from ..models.config import ModelConfig
from ..models.model import BEVLocModel
from .config import TrainConfig

__all__ = ["build_optimizer", "build_scheduler", "rng_state", "set_rng_state", "save_training", "load_training"]


def build_optimizer(model: BEVLocModel, cfg: TrainConfig) -> torch.optim.Optimizer:
    """AdamW with one parameter group per network (separate learning rates)."""
    groups = [
        {"params": list(model.ground.parameters()), "lr": cfg.lr_ground, "name": "ground"},
        {"params": list(model.coarse.parameters()), "lr": cfg.lr_coarse, "name": "coarse"},
        {"params": list(model.fine.parameters()), "lr": cfg.lr_fine, "name": "fine"},
    ]
    return torch.optim.AdamW(groups, weight_decay=cfg.weight_decay)


def build_scheduler(opt: torch.optim.Optimizer, cfg: TrainConfig) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up then cosine decay to 5 % of each group's rate."""

    def factor(step: int) -> float:
        if step < cfg.warmup_steps:
            return (step + 1) / cfg.warmup_steps
        t = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
        return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * t))

    return torch.optim.lr_scheduler.LambdaLR(opt, factor)


def rng_state() -> dict[str, Any]:
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def save_training(
    path: Path, model: BEVLocModel, opt: torch.optim.Optimizer, sched: Any, step: int, train_cfg: TrainConfig, extra: dict | None = None
) -> Path:
    """A checkpoint that both ``bevloc localize`` (model + config) and ``--resume`` can read."""
    return save_checkpoint(
        path,
        model.cfg,
        model.state_dict(),
        step=step,
        optimizer=opt.state_dict(),
        scheduler=sched.state_dict(),
        rng=rng_state(),
        train_config=to_dict(train_cfg),
        **(extra or {}),
    )


def load_training(path: Path, expected: ModelConfig) -> dict[str, Any]:
    """The payload of a training checkpoint, checked against the run's model config."""
    _, payload = load_checkpoint(path, expected)
    return payload
