"""The classical mode's per-frame work in plain numpy and OpenCV: the speed and behaviour reference.

``bevloc.matching.classical`` runs the classical registration (the paper's RGB baseline) on the
Rust kernels of ``bevloc._core``. This package computes the same thing, with the same
``ClassicalConfig``, the way one would write it without Rust: vectorised numpy for the lifting
and the statistics, OpenCV for the warps (``cv2.warpAffine``) and the correlations (``cv2.dft`` /
``cv2.mulSpectrums``). It calls no kernel of ``bevloc._core``. ``benchmarks/bench_reference.py``
times the two pipelines on the same frames (issue #18: the classical pipeline must be at least
3x this one), and ``tests/test_reference.py`` checks that they agree.

It is not ``tests/reference``: those are per-kernel test oracles written for clarity (explicit
loops, f64, scipy), far too slow to be a fair speed baseline.

Conventions (those of ``rust/src/lib.rs``): the map/world frame is the aerial map's metric CRS,
ENU, yaw counter-clockwise from grid east; the robot body frame ``base`` is FLU (REP 103) and is
also the lifting grid's frame; the camera optical frame is x right, y down, z forward.
Transforms are named ``T_target_source`` (``T_base_cam`` maps camera coordinates into the body
frame); SE(2) poses are ``[x, y, yaw]`` in metres and radians. A BEV cell ``(i, j)`` has axis 0
along +x (forward) and axis 1 along +y (left); the aerial target uses the same layout with axis 0
east and axis 1 north. Arrays that cross into the package (the rendered BEV, the target, the
volume) use its ``(C, X, Y)`` layout; the window's BEVs and the rotated templates are channel-last
``(X, Y, C)``, the layout OpenCV works on (each function's docstring says which).

* :mod:`.bev`: lifting one RGB-D frame into the coloured BEV, the odometry-warped window.
* :mod:`.scan`: the aerial target crop, rotated templates, the masked NCC volume, its statistics.
* :mod:`.classical`: the matcher (``ReferenceMatcher``): ``ClassicalMatcher`` with its scan in numpy/OpenCV.
"""

from __future__ import annotations

from .bev import ReferenceLocalBev, lift_colour_bev, relative_poses, warp_bev
from .classical import ReferenceMatcher
from .scan import ncc_volume, rotate_template, target_crop, volume_stats

__all__ = [
    "ReferenceLocalBev",
    "ReferenceMatcher",
    "lift_colour_bev",
    "ncc_volume",
    "relative_poses",
    "rotate_template",
    "target_crop",
    "volume_stats",
    "warp_bev",
]
