"""bevloc.train: samples, the BEVLoc objective, validation, exact resume, DDP and ``bevloc train``.

One tiny synthetic world (64 x 48 images, 12 frames per trajectory, one train and one validation
trajectory) and a tiny model (8-channel backbones, 2-frame windows, 9.6 m grid, 16 px chips).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module

from bevloc import _core

pytestmark = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="bevloc._core.Scene (synth-render) not built")

TINY = {
    "model": {
        "ground": {"backbone": {"out_channels": 8}, "grid": {"voxel_size": [0.3, 0.3, 3.0], "shape": [32, 32, 2], "origin": None},
                   "frames": 2, "bev_width": 8, "bev_out": 8, "embedding_dim": 8, "head_grid": 2},
        "coarse": {"backbone": {"out_channels": 8}, "embedding_dim": 8, "chip_px": 16, "head_grid": 2},
        "fine": {"backbone": {"out_channels": 8}, "embedding_dim": 8, "chip_px": 16, "head_grid": 2},
    },
    "train": {"steps": 4, "batch_size": 2, "warmup_steps": 1, "checkpoint_every": 2, "log_every": 1, "val_every": 100,
              "val_queries": 2, "num_workers": 0},
    "mining": {"n_offsets": 4, "n_rot": 4},
    "validation": {"fine_step_m": 1.5},
    "cells_per_axis": 3,
}


def tiny_config(**train):
    from bevloc.train.run import build_config

    cfg = build_config("small", TINY)
    return replace(cfg, train=replace(cfg.train, **train)) if train else cfg


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    out = tmp_path_factory.mktemp("train") / "w"
    cfg = preset("small")
    cfg = replace(cfg, camera=replace(cfg.camera, width=64, height=48), world=replace(cfg.world, size=300.0),
                  splits=replace(cfg.splits, frames=12, train=1, val=1))
    generate(cfg, out, progress=False)
    return out


@pytest.fixture(scope="module")
def samples(world):
    from bevloc.train.run import load_samples

    return load_samples(world, "train", tiny_config())


def test_sample_geometry_and_determinism(samples):
    from bevloc.train.samples import chip_geometry

    g = chip_geometry(samples.model_cfg)
    assert g.size_px == 16 and g.resolution == pytest.approx(9.6 / 16) and g.center_body == pytest.approx((0.0, 0.0))
    assert samples.base.config.cell_size == 32 and samples.base.config.crop_size == 96  # the BEV footprint, 3 cells
    a, b = samples[3], samples[3]
    for k in ("offset_chips", "offset_labels", "offset_dist_px", "rot_chips", "rot_delta"):
        assert torch.equal(a[k], b[k]), k
    samples.set_epoch(1)
    c = samples[3]
    samples.set_epoch(0)
    assert not torch.equal(a["rot_delta"], c["rot_delta"])  # a new epoch draws new samples
    assert not torch.equal(a["rot_delta"], samples[4]["rot_delta"])  # and so does another index
    assert a["offset_chips"].shape == (4, 3, 16, 16) and a["batch_chips"].shape == (2, 3, 16, 16)
    assert 0.0 <= float(a["offset_chips"].min()) and float(a["offset_chips"].max()) <= 1.0
    # labels and distances agree: positive iff the offset is shorter than tau_d (3 m = 10 map px)
    np.testing.assert_array_equal(a["offset_labels"].numpy() == 1, a["offset_dist_px"].numpy() < 3.0 / 0.3)
    # the within-batch chip of the last frame is the unrotated chip at the ground truth
    gt = a["gt"][-1].numpy()
    np.testing.assert_allclose(a["batch_chips"][-1].numpy(), samples.chips(gt[None, :2], gt[2:3])[0].numpy())
    np.testing.assert_allclose(a["batch_xy"].numpy(), a["gt"][:, :2].numpy())


def test_rotated_chip_is_the_rotated_map(samples):
    """A chip at yaw + pi is the chip at yaw turned by 180 degrees (the rotation negatives' geometry)."""
    gt = samples[0]["gt"][-1].numpy()
    a = samples.chips(gt[None, :2], gt[2:3])[0]
    b = samples.chips(gt[None, :2], gt[2:3] + np.pi)[0]
    np.testing.assert_allclose(b.numpy(), torch.flip(a, dims=(1, 2)).numpy(), atol=2e-3)


def test_objective_terms_are_finite_and_reach_all_encoders(samples):
    from bevloc.models.model import BEVLocModel
    from bevloc.train.objective import BEVLocObjective
    from bevloc.train.samples import collate

    cfg = tiny_config()
    torch.manual_seed(0)
    model = BEVLocModel(cfg.model)
    batch = collate([samples[0], samples[5]])
    assert batch["images"].shape == (2, 2, 3, 48, 64) and batch["images"].dtype == torch.float32
    assert float(batch["images"].max()) <= 1.0
    out = BEVLocObjective(cfg.train, cfg.losses, cfg.mining)(model, batch)
    assert set(out) == {"coarse", "offset", "rotation", "batch", "total"}
    for k, v in out.items():
        assert v.ndim == 0 and torch.isfinite(v), k
    w = cfg.train
    expected = w.w_coarse * out["coarse"] + w.w_offset * out["offset"] + w.w_rotation * out["rotation"] + w.w_batch * out["batch"]
    assert torch.allclose(out["total"], expected)
    out["total"].backward()
    for name in ("ground", "coarse", "fine"):
        enc = getattr(model, name)
        assert float(sum(p.grad.abs().sum() for p in enc.backbone.parameters() if p.grad is not None)) > 0, name
    # the image backbone of the ground branch is trained (the lifting is differentiable)
    assert all(p.grad is not None for p in model.ground.backbone.parameters())


def test_training_lowers_the_loss(samples):
    from bevloc.models.model import BEVLocModel
    from bevloc.train.objective import BEVLocObjective
    from bevloc.train.samples import collate

    cfg = tiny_config()
    torch.manual_seed(0)
    model = BEVLocModel(cfg.model)
    objective = BEVLocObjective(cfg.train, cfg.losses, cfg.mining)
    batch = collate([samples[1], samples[7]])
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(6):
        total = objective(model, batch)["total"]
        first = float(total.detach()) if first is None else first
        opt.zero_grad()
        total.backward()
        opt.step()
    with torch.no_grad():
        last = float(objective(model, batch)["total"])
    assert last < 0.8 * first, (first, last)


def test_validation_metrics(world, samples):
    from bevloc.models.model import BEVLocModel
    from bevloc.train.run import load_samples
    from bevloc.train.validate import ValidationConfig, query_indices, validate

    val = load_samples(world, "val", tiny_config())
    model = BEVLocModel(tiny_config().model).train()
    m = validate(model, val, ValidationConfig(max_queries=3, fine_step_m=1.5))
    assert model.training  # the mode is restored
    assert m["queries"] == 3 and m["uncovered"] == 0
    assert 0.0 <= m["recall@1"] <= m["recall@5"] <= m["recall@10"] == 1.0  # 9 cells: top 10 holds all
    assert 0.0 <= m["fine_rmse_m"] <= 3.0 * np.sqrt(2) + 1e-9
    np.testing.assert_array_equal(query_indices(10, 4), [0, 3, 6, 9])


class Crash:
    """The real objective, raising (as if the process were killed) at one call."""

    def __init__(self, objective, at: int):
        self.objective, self.at, self.calls = objective, at, 0

    def __call__(self, net, batch):
        self.calls += 1
        if self.calls == self.at:
            raise KeyboardInterrupt
        return self.objective(net, batch)


def test_kill_and_resume_reaches_the_same_weights(world, tmp_path):
    from bevloc.train.run import make_trainer

    cfg = tiny_config(steps=3, batch_size=1)
    straight, _ = make_trainer(world, tmp_path / "a", cfg, progress=False)
    straight.validate = None
    straight.run()
    crashed, _ = make_trainer(world, tmp_path / "b", cfg, progress=False)
    crashed.validate = None
    crashed.objective = Crash(crashed.objective, at=3)  # after the step-2 checkpoint, in step 3
    with pytest.raises(KeyboardInterrupt):
        crashed.run()
    resumed, _ = make_trainer(world, tmp_path / "b", cfg, progress=False)
    resumed.validate = None
    assert resumed.resume() and resumed.step == 2
    resumed.run()
    for (k, a), (_, b) in zip(straight.model.state_dict().items(), resumed.model.state_dict().items()):
        assert torch.equal(a, b), k


def test_far_offsets_and_init_from(world, tmp_path):
    """``mining.far_offsets`` adds negatives beyond sqrt(2) tau_d; ``train.init_from`` starts a run
    from a saved model's weights (and refuses a model of another shape)."""
    from bevloc.errors import CheckpointError
    from bevloc.models.model import BEVLocModel
    from bevloc.train.run import load_samples, make_trainer

    cfg = tiny_config()
    far = load_samples(world, "train", replace(cfg, mining=replace(cfg.mining, far_offsets=3, far_radius_m=8.0)))
    s = far[0]
    assert s["offset_chips"].shape[0] == cfg.mining.n_offsets + 3 and s["offset_labels"][-3:].sum() == 0
    d_m = s["offset_dist_px"][-3:].numpy() * far.map.resolution
    assert np.all(d_m >= np.sqrt(2) * cfg.mining.tau_d_m - 1e-4) and np.all(d_m < 8.0)
    torch.manual_seed(5)
    src = BEVLocModel(cfg.model)
    src.save(str(tmp_path / "src.pt"))
    trainer, _ = make_trainer(world, tmp_path / "run", tiny_config(init_from=str(tmp_path / "src.pt")), progress=False)
    for (k, a), (_, b) in zip(src.state_dict().items(), trainer.model.state_dict().items()):
        assert torch.equal(a, b), k
    other = BEVLocModel(replace(cfg.model, fine=replace(cfg.model.fine, chip_px=32)))
    other.save(str(tmp_path / "other.pt"))
    with pytest.raises(CheckpointError):
        make_trainer(world, tmp_path / "run2", tiny_config(init_from=str(tmp_path / "other.pt")), progress=False)


def _ddp_worker(rank: int, world_dir: str, out: str, port: int) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank))
    import torch.distributed as dist

    from bevloc.train.run import make_trainer

    trainer, _ = make_trainer(world_dir, Path(out) / "run", tiny_config(steps=2, batch_size=1), progress=False)
    trainer.validate = None
    trainer.run()
    torch.save(trainer.model.state_dict(), Path(out) / f"rank{rank}.pt")
    dist.destroy_process_group()


@pytest.mark.slow  # fresh interpreters (spawn / subprocess): ~25-35 s on 2 busy cores
def test_ddp_two_processes_keep_identical_replicas(world, tmp_path):
    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(str(world), str(tmp_path), port), nprocs=2, join=True)
    a, b = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    init = tiny_config().model
    from bevloc.models.model import BEVLocModel

    torch.manual_seed(0)
    fresh = BEVLocModel(init).state_dict()
    params = {n for n, _ in BEVLocModel(init).named_parameters()}
    for k in a:
        if k in params:  # gradients are all-reduced: the weights are bit-identical
            assert torch.equal(a[k], b[k]), k
        else:  # BN statistics: DDP broadcasts rank 0's at every forward; only the last update is local
            torch.testing.assert_close(a[k], b[k], rtol=0.05, atol=0.05, msg=k)
    assert any(not torch.equal(a[k], fresh[k]) for k in a if a[k].is_floating_point())  # it did train
    assert (tmp_path / "run" / "checkpoint.safetensors").is_file()


@pytest.mark.slow  # fresh interpreters (spawn / subprocess): ~25-35 s on 2 busy cores
def test_cli_smoke_and_resume(world, tmp_path):
    cfg_file = tmp_path / "tiny.json"
    cfg_file.write_text(json.dumps(TINY))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "python")}
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "bevloc", "train", str(world), "--out", str(run), "--config", str(cfg_file), "--no-progress"]
    r = subprocess.run([*cmd, "--steps", "2"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "step 2" in r.stdout and "recall@1" in r.stdout
    rows = (run / "log.csv").read_text().splitlines()
    assert rows[0].startswith("step,epoch,samples_per_s,coarse,offset,rotation,batch,total") and len(rows) == 3
    vals = [json.loads(line) for line in (run / "validation.jsonl").read_text().splitlines()]
    assert [v["step"] for v in vals] == [0, 2]  # the untrained model, then the end of training
    from bevloc.errors import ConfigError
    from bevloc.train.run import train

    with pytest.raises(ConfigError, match="--resume"):  # never overwrites a run
        train(world, run, tiny_config())
    more = subprocess.run([sys.executable, "-m", "bevloc", "train", str(world), "--out", str(run), "--resume",
                           "--steps", "3", "--no-progress"], capture_output=True, text=True, env=env, timeout=120)
    assert more.returncode == 0, more.stderr
    assert "step 3" in more.stdout


def test_bad_config_names_the_field(tmp_path):
    from bevloc.errors import ConfigError
    from bevloc.train.run import build_config

    with pytest.raises(ConfigError, match="lr_grund"):
        build_config("small", {"train": {"lr_grund": 1.0}})
    with pytest.raises(ConfigError, match="preset"):
        build_config("huge")


def test_bad_inputs_raise_named_errors(world, samples, tmp_path):
    from bevloc.data import SampleConfig, SynthDataset
    from bevloc.errors import ConfigError
    from bevloc.train.samples import TrainSamples, collate

    ds = SynthDataset(world, "train", config=SampleConfig(window=3, crop_size=96, cell_size=32))
    with pytest.raises(ConfigError, match=r"SampleConfig.window: expected 2 \(GroundConfig.frames\), got 3"):
        TrainSamples(ds, samples.model_cfg)
    with pytest.raises(ConfigError, match="collate"):
        collate([])


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error raised when no CUDA device exists")
def test_cli_cuda_without_a_gpu(world, tmp_path, capsys):
    from bevloc.cli import main

    assert main(["train", str(world), "--out", str(tmp_path / "r"), "--device", "cuda", "--no-progress"]) == 2
    assert "no CUDA device" in capsys.readouterr().err


def test_augmented_samples_keep_their_geometry(world, samples):
    """With ``augment`` on, a sample has the same geometry (offsets, rotations, GT) and deterministic
    colours; the ground frames and every aerial chip are jittered; validation is never jittered."""
    from bevloc.train.augment import AugmentConfig
    from bevloc.train.run import load_samples

    aug = AugmentConfig(brightness=0.3, contrast=0.3, saturation=0.3, hue_deg=20.0)
    jittered = replace(samples, augment=aug)
    a, b, plain = jittered[2], jittered[2], samples[2]
    for k in ("rot_delta", "offset_dist_px", "gt"):
        assert torch.equal(a[k], plain[k]), k
    for k in ("rgb", "cells", "offset_chips", "rot_chips", "batch_chips"):
        assert torch.equal(a[k], b[k]), k
        assert a[k].dtype == plain[k].dtype and a[k].shape == plain[k].shape
        assert not torch.equal(a[k], plain[k]), k
    cfg = replace(tiny_config(), augment=aug)
    assert load_samples(world, "train", cfg).augment == aug
    assert not load_samples(world, "val", cfg).augment.enabled


class _Windows:
    """A stand-in window dataset: ``n`` windows over a map of ``res`` m/px."""

    def __init__(self, n: int, res: float, tag: str) -> None:
        from types import SimpleNamespace

        self.n, self.tag = n, tag
        self.map = SimpleNamespace(resolution=res, tag=tag)
        self.config = SimpleNamespace(window=2)

    def __len__(self) -> int:
        return self.n

    def sample(self, k, crop_offset=(0.0, 0.0)):
        assert 0 <= k < self.n
        return {"tag": self.tag, "k": k}


def test_pooled_dataset_balances_its_members_and_refuses_mixed_resolutions():
    from bevloc.data import PooledDataset
    from bevloc.errors import ConfigError

    small, large = _Windows(3, 0.3, "syn"), _Windows(7, 0.3, "real")
    plain = PooledDataset([small, large])
    assert len(plain) == 10 and plain.sample(3) == {"tag": "real", "k": 0} and plain.map_of(3).tag == "real"
    balanced = PooledDataset([small, large], balance=True)
    assert len(balanced) == 14
    tags = [balanced.sample(k)["tag"] for k in range(len(balanced))]
    assert tags.count("syn") == tags.count("real") == 7
    assert sorted({balanced.sample(k)["k"] for k in range(7)}) == [0, 1, 2]  # the small member's windows, repeated
    assert PooledDataset([plain, _Windows(2, 0.3, "x")]).map_of(11).tag == "x"  # pools nest
    with pytest.raises(ConfigError, match="resolution"):
        PooledDataset([small, _Windows(4, 0.5, "coarse")])


def test_training_on_two_folders_pools_them_and_validates_each(world, tmp_path):
    """``bevloc train A B``: one pool of both folders' train windows; each folder's validation
    split on its own, prefixed with the folder's name."""
    from bevloc.train.run import load_samples, make_trainer

    (tmp_path / "syn").symlink_to(world, target_is_directory=True)
    (tmp_path / "real").symlink_to(world, target_is_directory=True)
    cfg = tiny_config(steps=1, batch_size=1)
    one = load_samples(world, "train", cfg)
    two = load_samples([tmp_path / "syn", tmp_path / "real"], "train", cfg)
    assert len(two) == 2 * len(one)
    a, b = one[0], two[len(one)]  # the second folder's first window: the same frames and ground truth
    assert torch.equal(a["gt"], b["gt"]) and torch.equal(a["rgb"], b["rgb"])
    trainer, validation = make_trainer([tmp_path / "syn", tmp_path / "real"], tmp_path / "run", cfg, progress=False)
    metrics = validation(trainer.model)
    assert {"syn/recall@1", "real/recall@1", "syn/fine_rmse_m", "real/queries"} <= set(metrics)
    assert metrics["syn/recall@1"] == metrics["real/recall@1"]  # the same validation windows
