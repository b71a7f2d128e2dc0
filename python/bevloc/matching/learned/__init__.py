"""Learned mode: the paper's coarse-to-fine matching with the BEVLoc networks (§III-E).

1. **Coarse** (AeroBEV, ``coarse``): the map-aligned crop of ``cells_per_axis`` x
   ``cells_per_axis`` cells around the *current estimate* (never the ground truth) is encoded cell
   by cell into ``E_AC``; the ``top_k`` cells by ``E_AC . E_G`` are the coarse matches, weighted
   with the paper's rule (the best three carry 70 %). While the estimate is confident, tracking
   skips this step and scans one window around the estimate.
2. **Fine** (AeroBEVFine, ``fine``): around each coarse match, robot-aligned chips at offsets
   ``x, y`` in ``[-G/2, G/2]`` every ``fine_step_m`` (1 m) and at yaws ``theta`` in ``[-20, 20]``
   degrees around the yaw estimate are scored by ``E_AF . E_G`` (chips mode with a cache of chip
   embeddings, or the dense mode). ``theta = 0`` gives the position volume; the rotated volumes
   are the paper's outlier test.
3. **Assessment** (``assess``): the volumes become one distribution over world positions,
   ``p ∝ w_k exp(score / T)`` over every cell's window, with ``T`` the temperature calibrated on
   the validation split (``bevloc.train.calibrate``); its mean is the registration and
   ``Sigma = sum_i p_i (x_i - mu)(x_i - mu)^T`` (plus a floor) its covariance, in the world frame.
   Beyond the paper, the rotated chips also measure the heading, axes the scores do not constrain
   (a trail) are marked unobserved, and the outlier tests reject.

``LearnedMatcher`` (``matcher``) composes the three steps into a ``bevloc.matching.Matcher`` of the
``LearnedGround`` window (``ground``); ``LearnedConfig`` (``config``) holds every setting, each
documented at its field.

Frames: chips and crops use the BEV layout of ``rust/src/lib.rs`` (axis 1 = the chip's forward
+x, axis 2 = its left +y); a lattice offset ``(du, dv)`` of a window at yaw ``psi`` is the world
offset ``R(psi) (du, dv)``.
"""

from __future__ import annotations

from .config import DEFAULT_TEMPERATURE, LearnedConfig, learned_temperature
from .fine import FineWindow
from .ground import LearnedGround
from .matcher import LearnedMatcher

__all__ = ["DEFAULT_TEMPERATURE", "FineWindow", "LearnedConfig", "LearnedGround", "LearnedMatcher", "learned_temperature"]
