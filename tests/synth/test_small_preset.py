"""``bevloc synth OUT`` (the small preset) makes a world every command accepts: a train, a
validation and a test trajectory, so ``bevloc eval OUT`` runs on it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bevloc import _core
from bevloc.synth import preset
from bevloc.synth.splits import plan_trajectories
from bevloc.synth.trails import make_trails


def test_small_preset_has_a_trajectory_in_every_split():
    sp = preset("small").splits
    assert sp.train >= 1 and sp.val >= 1 and sp.test >= 1
    assert sp.frames * (sp.train + sp.val) + sp.frames_of("test") * sp.test <= 120  # still seconds to generate


@pytest.mark.parametrize("seed", range(12))
def test_small_preset_routes_exist_for_any_seed(seed):
    """Each split drives in its own zone; the small world's trails must reach every zone."""
    cfg = preset("small", seed=seed)
    w = cfg.world
    net = make_trails(np.random.default_rng(np.random.SeedSequence(seed).spawn(8)[1]), w.size, w.trail_nodes_per_km2,
                      w.trail_width, w.road_width)
    flat = np.zeros((int(w.size / w.height_res),) * 2, np.float32)
    plans = plan_trajectories(cfg, net, flat, {"train": 1, "val": 1, "test": 1}, seed)
    assert sorted(p.split for p in plans) == ["test", "train", "val"]


@pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")
def test_eval_accepts_a_small_preset_world(tmp_path):
    from bevloc.cli import main
    from bevloc.synth.pipeline import generate

    cfg = preset("small")
    cfg = replace(cfg, camera=replace(cfg.camera, width=160, height=120), splits=replace(cfg.splits, frames=12))
    world = tmp_path / "small"
    generate(cfg, world, progress=False)
    doc = json.loads((world / "splits.json").read_text())
    assert len(doc["world"]["val"]) == 1 and len(doc["world"]["test"]) == 1
    out = tmp_path / "eval"
    assert main(["eval", str(world), "--out", str(out), "--no-default-model", "--max-frames", "12", "--max-queries", "2", "--quiet"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert "test" in res["worlds"]
