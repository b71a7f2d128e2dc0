"""The synthetic off-road world behind ``bevloc synth``: a procedural forest with trails, a robot
with a forward RGB-D camera, drifting odometry and GPS, written as ROS bags plus an aerial map
rendered from a different "day" (see ``bevloc.synth.config`` for every setting).

``generate(config, out_dir) -> Path`` (``bevloc.synth.pipeline``) runs the whole thing; it is
imported lazily so that ``bevloc --help`` stays fast.
"""

from __future__ import annotations

from typing import Any

from .config import PRESETS, SynthConfig, preset

__all__ = ["PRESETS", "SynthConfig", "generate", "preset"]


def __getattr__(name: str) -> Any:
    if name == "generate":
        from .pipeline import generate

        return generate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
