"""Shared fixtures."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory):
    """``tiny_world(frames)`` -> folder of a small-preset synthetic world with a 160 x 120 camera
    and ``frames`` images; each frame count is generated once per test session."""
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    made: dict[int, Path] = {}

    def make(frames: int) -> Path:
        if frames not in made:
            cfg = preset("small")
            cfg = replace(cfg, camera=replace(cfg.camera, width=160, height=120),
                          splits=replace(cfg.splits, frames=frames, val=0, test=0))  # one (train) bag: fast
            out = tmp_path_factory.mktemp(f"tiny{frames}") / "w"
            generate(cfg, out, progress=False)
            made[frames] = out
        return made[frames]

    return make
