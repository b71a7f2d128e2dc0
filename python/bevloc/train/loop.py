"""The training loop: steps, logging, validation, atomic checkpoints (``checkpoint.safetensors``), exact resume, NaN guard, DDP.

The loop knows nothing about the data format: it is given ``make_loader(epoch)`` (an iterable of
batches whose order depends only on the seed and the epoch), ``objective(model, batch) -> dict``
of scalar losses with a ``"total"`` entry, and ``validate(model) -> dict`` of metrics.

Exact resume: a checkpoint stores the model, optimiser, scheduler, step, the epoch and how many
batches of it were consumed, and the RNG states; ``--resume`` rebuilds the loader of that epoch,
skips the consumed batches and continues — the same weights as an uninterrupted run (a test checks
it). Under ``torch.distributed`` (torchrun; gloo on CPU, nccl on GPU) the model is wrapped in DDP
and only rank 0 writes logs and checkpoints.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist

from .._progress import progress
from ..errors import BevlocError, CheckpointError
from ..models.model import BEVLocModel
from .config import TrainConfig
from .state import build_optimizer, build_scheduler, load_training, save_training, set_rng_state

__all__ = ["CHECKPOINT_NAME", "Trainer", "NonFiniteLossError", "TrainResult", "run_checkpoint"]


#: the training checkpoint in a run folder (``bevloc.models.checkpoint`` format)
CHECKPOINT_NAME = "checkpoint.safetensors"
#: the pickled checkpoint of runs made before format version 2 (refused; ``bevloc convert``)
LEGACY_CHECKPOINT_NAME = "checkpoint.pt"


def run_checkpoint(run_dir: str | Path) -> Path:
    """The checkpoint file of a run folder: ``checkpoint.safetensors``, or the legacy
    ``checkpoint.pt`` when only that exists (loading it then refuses it with the conversion hint)."""
    run_dir = Path(run_dir)
    new = run_dir / CHECKPOINT_NAME
    legacy = run_dir / LEGACY_CHECKPOINT_NAME
    return legacy if not new.is_file() and legacy.is_file() else new


class NonFiniteLossError(BevlocError, FloatingPointError):
    """A loss became NaN or infinite; the last good checkpoint was saved before raising."""


@dataclass(frozen=True)
class TrainResult:
    step: int
    checkpoint: Path
    seconds: float
    last_losses: dict[str, float]
    last_validation: dict[str, float]


def _rank() -> int:
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


class Trainer:
    """Runs ``cfg.steps`` optimiser steps of ``objective`` over ``make_loader`` batches."""

    def __init__(
        self,
        cfg: TrainConfig,
        model: BEVLocModel,
        run_dir: str | Path,
        make_loader: Callable[[int], Iterable[Any]],
        objective: Callable[[torch.nn.Module, Any], dict[str, torch.Tensor]],
        validate: Callable[[BEVLocModel], dict[str, float]] | None = None,
        progress: bool = True,
    ) -> None:
        self.cfg = cfg
        self.model = model.to(cfg.device)
        self.run_dir = Path(run_dir)
        self.make_loader = make_loader
        self.objective = objective
        self.validate = validate
        self.progress = progress and _rank() == 0
        self.opt = build_optimizer(self.model, cfg)
        self.sched = build_scheduler(self.opt, cfg)
        self.step = 0
        self.epoch = 0
        self.batch_in_epoch = 0
        self.net: torch.nn.Module = self.model
        if dist.is_available() and dist.is_initialized():
            from torch.nn.parallel import DistributedDataParallel

            self.net = DistributedDataParallel(self.model, device_ids=None if cfg.device == "cpu" else [torch.device(cfg.device).index or 0])

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / CHECKPOINT_NAME

    def resume(self) -> bool:
        """Load ``run_dir/checkpoint.safetensors`` if present; True when resumed. A run folder with
        only an old pickled ``checkpoint.pt`` raises CheckpointError (``bevloc convert``)."""
        if not self.checkpoint_path.is_file():
            legacy = self.run_dir / LEGACY_CHECKPOINT_NAME
            if legacy.is_file():
                raise CheckpointError(f"--resume: {legacy} is an old pickled checkpoint, which bevloc no longer loads (unpickling can "
                                      f"run code); if you trust it: bevloc convert --trust-pickle {legacy} {self.checkpoint_path}")
            return False
        payload = load_training(self.checkpoint_path, self.model.cfg)
        self.model.load_state_dict(payload["model"])
        self.opt.load_state_dict(payload["optimizer"])
        self.sched.load_state_dict(payload["scheduler"])
        self.step = int(payload["step"])
        self.epoch = int(payload.get("epoch", 0))
        self.batch_in_epoch = int(payload.get("batch_in_epoch", 0))
        set_rng_state(payload["rng"])
        return True

    def _save(self) -> Path:
        if _rank() == 0:
            save_training(self.checkpoint_path, self.model, self.opt, self.sched, self.step, self.cfg,
                          {"epoch": self.epoch, "batch_in_epoch": self.batch_in_epoch})
        return self.checkpoint_path

    def _log(self, row: dict[str, Any]) -> None:
        if _rank() != 0:
            return
        path = self.run_dir / "log.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)

    def _validate(self) -> dict[str, float]:
        if self.validate is None or _rank() != 0:
            return {}
        self.model.eval()
        with torch.no_grad():
            metrics = self.validate(self.model)
        self.model.train()
        with (self.run_dir / "validation.jsonl").open("a") as f:
            f.write(json.dumps({"step": self.step, **metrics}) + "\n")
        return metrics

    def run(self) -> TrainResult:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        last: dict[str, float] = {}
        val: dict[str, float] = {}
        bar = progress(total=self.cfg.steps, initial=self.step, disable=not self.progress, unit="step", desc="train", file=sys.stderr)
        self.model.train()
        samples = 0
        while self.step < self.cfg.steps:
            loader = iter(self.make_loader(self.epoch))
            skipped = self.batch_in_epoch
            for _ in range(skipped):  # resume mid-epoch: skip what was consumed
                next(loader, None)
            exhausted = True
            for batch in loader:
                exhausted = False
                losses = self.objective(self.net, batch)
                total = losses["total"]
                if not torch.isfinite(total):
                    bad = {k: float(v.detach()) for k, v in losses.items()}
                    raise NonFiniteLossError(
                        f"non-finite loss at step {self.step} (epoch {self.epoch}, batch {self.batch_in_epoch}): {bad}; "
                        f"the last good checkpoint is {self._save()}"
                    )
                self.opt.zero_grad(set_to_none=True)
                total.backward()
                if self.cfg.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
                self.opt.step()
                self.sched.step()
                self.step += 1
                self.batch_in_epoch += 1
                samples += self.cfg.batch_size
                last = {k: float(v.detach()) for k, v in losses.items()}
                rate = samples / max(1e-9, time.time() - t0)
                bar.update(1)
                bar.set_postfix(loss=f"{last['total']:.3f}", samples_s=f"{rate:.1f}")
                if self.step % self.cfg.log_every == 0:
                    self._log({"step": self.step, "epoch": self.epoch, "samples_per_s": round(rate, 3),
                               **{k: round(v, 6) for k, v in last.items()},
                               **{f"lr_{g['name']}": g["lr"] for g in self.opt.param_groups}})
                if self.step % self.cfg.checkpoint_every == 0:
                    self._save()
                if self.step % self.cfg.val_every == 0:
                    val = self._validate()
                if self.step >= self.cfg.steps:
                    break
            else:
                if exhausted and skipped == 0:
                    raise BevlocError(f"the training loader of epoch {self.epoch} yielded no batch")
                self.epoch += 1
                self.batch_in_epoch = 0
        bar.close()
        path = self._save()
        if self.step % self.cfg.val_every != 0:
            val = self._validate()
        return TrainResult(self.step, path, time.time() - t0, last, val)

