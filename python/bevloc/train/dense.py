"""Training of the dense matcher (``bevloc.models.dense``) on ``bevloc.train.dense_data`` windows.

A step draws ``batch`` windows (each folder equally often, so a small real-orthophoto set is not
drowned by a synthetic one), and for each:

* a sub-crop of the aerial raster shifted at random, so the true position is anywhere in the
  ``(2 search + 1)^2`` offsets of the volume (the matcher searches around an estimate that is off);
* ``yaws`` scanned: ``R`` yaws ``yaw_step_deg`` apart around the true heading plus a random
  offset of up to half a step, the true one at a random index (the matcher's prior heading is
  off too);
* colour jitter on the ground side (per-channel gain, bias and gamma: another date, another
  camera) — the networks standardise their inputs, so what the jitter teaches is the non-linear
  part.

The loss is the negative log-likelihood of the true (yaw, x, y) cell in ``softmax(score / T)``
over the whole volume. Validation (every ``val_every`` steps, fixed draws) reports the NLL, the
share of windows whose softmax mean lies within 1 m and 2 m of the truth, and the mean squared
Mahalanobis distance of that error under the volume's own covariance (2 when calibrated). The
best validation NLL is kept.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .._atomic import write_json_atomic
from ..errors import ConfigError
from ..matching.volume import volume_stats
from ..models.dense import DenseMatcherNet, DenseNetConfig
from .dense_data import DenseWindows

__all__ = ["DenseTrainConfig", "train_dense", "sample_batch", "evaluate_dense"]


@dataclass(frozen=True)
class DenseTrainConfig:
    """Settings of ``train_dense``."""

    net: DenseNetConfig = field(default_factory=DenseNetConfig)
    steps: int = 1500
    batch: int = 8
    lr: float = 1.5e-3
    weight_decay: float = 1e-4
    search_cells: int = 14  #: offsets per side of the true position in a training volume (8.4 m at 0.6 m cells)
    yaws: int = 9  #: yaws per training volume
    yaw_step_deg: float = 2.5  #: as ``ClassicalConfig.yaw_step_deg``
    jitter: bool = True  #: colour jitter on the ground side
    val_every: int = 250
    val_windows: int = 200  #: per validation folder
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch < 1 or self.search_cells < 1 or self.yaws < 1 or not self.lr > 0:
            raise ConfigError(f"DenseTrainConfig: steps, batch, search_cells, yaws >= 1 and lr > 0, got {self}")


def sample_batch(w: DenseWindows, idx: np.ndarray, rng: np.random.Generator, cfg: DenseTrainConfig,
                 jitter: bool) -> tuple[dict[str, torch.Tensor], np.ndarray]:
    """The tensors of windows ``idx`` (module doc) and the true cell (N, 3) as (yaw index, u, v)."""
    crop = w.aerial.shape[-1]
    s = w.colour.shape[-1]
    side = s + 2 * cfg.search_cells
    if side > crop:
        raise ConfigError(f"search_cells {cfg.search_cells}: needs a crop of {side} cells, the windows have {crop}")
    step = math.radians(cfg.yaw_step_deg)
    cols, wts, aers, vals, yaws, truth = [], [], [], [], [], []
    for k in idx:
        ou, ov = rng.integers(0, crop - side + 1, size=2)
        j = int(rng.integers(0, cfg.yaws))
        delta = rng.uniform(-0.5, 0.5) * step
        colour = w.colour[k].astype(np.float32) / 255.0
        if jitter:
            gain = rng.uniform(0.75, 1.25, (3, 1, 1))
            bias = rng.uniform(-0.08, 0.08, (3, 1, 1))
            gamma = rng.uniform(0.7, 1.4, (3, 1, 1))
            colour = np.clip(gain * colour ** gamma + bias, 0.0, 1.0).astype(np.float32)
        cols.append(colour)
        wts.append(w.weight[k].astype(np.float32) / 255.0)
        aers.append(w.aerial[k, :, ou:ou + side, ov:ov + side].astype(np.float32) / 255.0)
        vals.append(w.valid[k, ou:ou + side, ov:ov + side].astype(np.float32))
        yaws.append(w.yaw[k] + delta + (np.arange(cfg.yaws) - j) * step)
        c = crop // 2 - (s - 1) // 2
        truth.append((j, c - ou, c - ov))
    t = lambda a: torch.from_numpy(np.stack(a))  # noqa: E731
    return {"colour": t(cols), "weight": t(wts), "aerial": t(aers), "valid": t(vals), "yaws": t(yaws)}, np.asarray(truth)


def _nll(scores: torch.Tensor, temperature: torch.Tensor, truth: np.ndarray) -> torch.Tensor:
    """Mean NLL of the true cells over the windows whose true cell has a score (a window whose
    true offset overlaps too little of the map scores -inf there and is left out before the
    softmax: a row of -inf would give NaN gradients even at zero weight)."""
    n = scores.shape[0]
    r, u, v = (torch.from_numpy(truth[:, i]) for i in range(3))
    ok = torch.isfinite(scores[torch.arange(n), r, u, v])
    if not bool(ok.any()):
        return scores.sum() * 0.0
    s = scores[ok]
    # -inf scores (too little overlap) must not be divided by the learned temperature: their
    # d(s / T)/dT is infinite and, times their zero probability, NaN
    finite = torch.isfinite(s)
    logits = torch.where(finite, torch.where(finite, s, torch.zeros_like(s)) / temperature, torch.full_like(s, -1e9))
    logp = torch.log_softmax(logits.reshape(len(s), -1), dim=1).reshape(s.shape)
    return -logp[torch.arange(len(s)), r[ok], u[ok], v[ok]].mean()


@torch.no_grad()
def evaluate_dense(net: DenseMatcherNet, w: DenseWindows, cfg: DenseTrainConfig, n: int, seed: int = 1) -> dict[str, float]:
    """Validation figures over ``n`` fixed draws of ``w`` (module doc)."""
    net.eval()
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(w), size=min(n, len(w)), replace=False)
    cell = w.cell
    nll, err, d2 = [], [], []
    for b in range(0, len(idx), cfg.batch):
        batch, truth = sample_batch(w, idx[b:b + cfg.batch], rng, cfg, jitter=False)
        scores = net.volume(batch["colour"], batch["weight"], batch["aerial"], batch["valid"], batch["yaws"])
        ok = torch.isfinite(scores[torch.arange(len(truth)), *(torch.from_numpy(truth[:, i]) for i in range(3))]).numpy()
        if not ok.any():
            continue
        scores, truth = scores[torch.from_numpy(ok)], truth[ok]
        nll.append(float(_nll(scores, net.log_temperature.exp(), truth)) * len(truth))
        u = np.arange(scores.shape[2]) * cell  # offset index -> metres (the volume's own lattice)
        v = np.arange(scores.shape[3]) * cell
        yaws = batch["yaws"][torch.from_numpy(ok)].numpy()
        for q, (_, tu, tv), y in zip(scores.numpy().astype(np.float32), truth, yaws):
            st = volume_stats(q, u, v, y.astype(np.float64), net.temperature)
            e = st.mean - np.array([tu, tv]) * cell
            err.append(float(np.hypot(*e)))
            d2.append(float(e @ np.linalg.solve(st.cov + np.eye(2) * 1e-6, e)))
    err_a = np.asarray(err)
    return {"nll": float(np.sum(nll) / max(len(err), 1)), "within_1m": float((err_a < 1.0).mean()), "within_2m": float((err_a < 2.0).mean()),
            "median_error_m": float(np.median(err_a)), "mean_d2": float(np.mean(d2)), "temperature": net.temperature}


def train_dense(train: list[DenseWindows], val: dict[str, DenseWindows], out: str | Path, cfg: DenseTrainConfig = DenseTrainConfig(),
                log=print) -> dict:
    """Train a ``DenseMatcherNet`` (module doc); writes ``out`` (safetensors, the best validation NLL)
    and ``out``.json (the history). Returns the history."""
    from ..models.dense import save_dense

    if not train:
        raise ConfigError("train_dense: no training windows")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    net = DenseMatcherNet(cfg.net)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.steps, pct_start=0.05)
    history: dict = {"config": asdict(cfg), "train": [], "val": []}
    best = math.inf
    out = Path(out)
    t0 = time.perf_counter()

    def validate(step: int) -> None:
        nonlocal best
        row = {"step": step, "seconds": time.perf_counter() - t0}
        for name, w in val.items():
            row.update({f"{name}/{k}": v for k, v in evaluate_dense(net, w, cfg, cfg.val_windows).items()})
        total = float(np.mean([row[f"{name}/nll"] for name in val])) if val else -step
        row["nll"] = total
        if total < best:
            best = total
            save_dense(out, net, {"step": step, "validation": row})
        history["val"].append(row)
        log(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
        net.train()

    validate(0)
    running = []
    for step in range(1, cfg.steps + 1):
        f = int(rng.integers(0, len(train)))
        idx = rng.integers(0, len(train[f]), size=cfg.batch)
        # one folder per batch keeps the crops' valid masks comparable; folders alternate by draw
        batch, truth = sample_batch(train[f], idx, rng, cfg, jitter=cfg.jitter)
        scores = net.volume(batch["colour"], batch["weight"], batch["aerial"], batch["valid"], batch["yaws"])
        loss = _nll(scores, net.log_temperature.exp(), truth)
        if not torch.isfinite(loss):
            raise ConfigError(f"train_dense: the loss is {loss.item()} at step {step} (lower lr?)")
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        sched.step()
        running.append(loss.item())
        if step % 25 == 0:
            history["train"].append({"step": step, "nll": float(np.mean(running)), "temperature": net.temperature,
                                     "seconds": time.perf_counter() - t0})
            log(f"step {step}: nll {np.mean(running):.3f}, T {net.temperature:.4f}, {time.perf_counter() - t0:.0f} s")
            running = []
        if step % cfg.val_every == 0 or step == cfg.steps:
            validate(step)
    if not val:
        save_dense(out, net, {"step": cfg.steps})
    write_json_atomic(out.with_suffix(".json"), history)
    return history
