"""The training loop: exact resume after a crash, the NaN guard, per-network learning rates."""

import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module

from bevloc import losses, mining
from bevloc.models import AerialConfig, BackboneConfig, GroundConfig, ModelConfig
from bevloc.models.model import BEVLocModel
from bevloc.grid import GridSpec
from bevloc.train.config import TrainConfig
from bevloc.train.loop import NonFiniteLossError, Trainer

BB = BackboneConfig(name="resnet-small", out_channels=8)


def tiny_model() -> BEVLocModel:
    torch.manual_seed(0)
    grid = GridSpec(voxel_size=(0.5, 0.5, 2.0), shape=(16, 16, 2))
    return BEVLocModel(ModelConfig(
        ground=GroundConfig(backbone=BB, grid=grid, frames=1, bev_width=8, bev_out=8, embedding_dim=8, head_grid=2),
        coarse=AerialConfig(backbone=BB, embedding_dim=8, chip_px=16, head_grid=2),
        fine=AerialConfig(backbone=BB, embedding_dim=8, chip_px=16, head_grid=2),
    ))


def make_loader(epoch: int):
    g = torch.Generator().manual_seed(1000 + epoch)
    return [(torch.rand(6, 3, 16, 16, generator=g), torch.rand(4, 3, 16, 16, generator=g)) for _ in range(3)]


class Objective:
    """Aerial-only objective on fixed random chips with the paper's coarse and rotation losses."""

    def __init__(self, crash_at: int | None = None, nan_at: int | None = None):
        self.calls = 0
        self.crash_at, self.nan_at = crash_at, nan_at

    def __call__(self, net, batch):
        self.calls += 1
        if self.crash_at is not None and self.calls == self.crash_at:
            raise KeyboardInterrupt  # stands in for the process being killed
        cells, rot = batch
        e_c = net.coarse(cells)
        e_f = net.fine(rot)
        e_g = e_c[0].detach().roll(1)
        e_g = e_g / e_g.norm()
        neg = mining.mine_coarse_negatives(e_c @ e_g, positive=0)
        total = losses.coarse_loss(e_g, e_c, 0, neg) + losses.rotation_loss(e_g, e_f, torch.tensor([0.0, 0.3, 1.0, 3.0]))
        if self.nan_at is not None and self.calls == self.nan_at:
            total = total * float("nan")
        return {"total": total}


def cfg(**kw) -> TrainConfig:
    base = dict(steps=6, batch_size=1, warmup_steps=2, checkpoint_every=2, log_every=1, val_every=100, num_workers=0)
    base.update(kw)
    return TrainConfig(**base)


def test_resume_reaches_the_same_weights(tmp_path):
    straight = tiny_model()
    Trainer(cfg(), straight, tmp_path / "a", make_loader, Objective(), progress=False).run()

    crashed = tiny_model()
    with pytest.raises(KeyboardInterrupt):
        Trainer(cfg(), crashed, tmp_path / "b", make_loader, Objective(crash_at=5), progress=False).run()
    resumed = tiny_model()
    t = Trainer(cfg(), resumed, tmp_path / "b", make_loader, Objective(), progress=False)
    assert t.resume() and t.step == 4 and t.epoch == 1 and t.batch_in_epoch == 1
    t.run()
    for (k, a), (_, b) in zip(straight.state_dict().items(), resumed.state_dict().items()):
        assert torch.equal(a, b), k


def test_nan_stops_with_step_and_keeps_a_checkpoint(tmp_path):
    model = tiny_model()
    with pytest.raises(NonFiniteLossError, match=r"step 3 \(epoch 1, batch 0\)"):
        Trainer(cfg(), model, tmp_path, make_loader, Objective(nan_at=4), progress=False).run()
    assert (tmp_path / "checkpoint.safetensors").is_file()


def test_separate_learning_rates(tmp_path):
    t = Trainer(cfg(warmup_steps=1), tiny_model(), tmp_path, make_loader, Objective(), progress=False)
    lrs = {g["name"]: g["lr"] for g in t.opt.param_groups}
    assert lrs == {"ground": 2.5e-4, "coarse": 5e-4, "fine": 1e-4}
