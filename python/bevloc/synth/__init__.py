"""The synthetic off-road world behind ``bevloc synth``: a procedural forest with trails, a robot
with a forward RGB-D camera, drifting odometry and GPS, written as ROS bags plus an aerial map
rendered from a different "day" (see ``bevloc.synth.config`` for every setting).

``bevloc.synth.pipeline.generate(config, out_dir) -> Path`` runs the whole thing (it is not
imported here, so that ``bevloc --help``, which imports ``synth.cli``, stays fast).
"""

from __future__ import annotations

from .config import PRESETS, SynthConfig, preset

__all__ = ["PRESETS", "SynthConfig", "preset"]
