"""The classical registration in numpy and OpenCV: ``ClassicalMatcher``'s decisions.

``ReferenceMatcher.register(window, prior)`` (inherited) renders the window's coloured BEV and
narrows the search to the prior's covariance; its ``scan`` cuts the aerial target around the prior, scans the
masked NCC volume over (x, y, yaw) and turns it into a ``Registration``: the softmax mean position
and yaw, the covariance plus the floor, and the same outlier tests (coverage, peak NCC, peak
margin over the best peak more than 2 m away, spread) with the same reasons. Every setting comes
from the ``ClassicalConfig`` it is given, so both matchers run with the same settings.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from ..matching.classical import ClassicalMatcher
from ..types import Registration, RegistrationDiagnostics, ScanVolume, wrap_angle
from .scan import ncc_volume, target_crop, volume_stats

__all__ = ["ReferenceMatcher"]


class ReferenceMatcher(ClassicalMatcher):
    """``ClassicalMatcher`` with its scan (target crop, NCC volume, statistics, outlier tests) in
    numpy/OpenCV. The glue around it is inherited unchanged: the map test of the prior, the
    search window from the prior's covariance and the timings of ``register``; none of it calls a
    kernel (``tests/test_reference.py`` runs a drive with every ``_core`` function raising)."""

    def scan(self, stamp: float, colour: np.ndarray, weight: np.ndarray, prior_xy: npt.ArrayLike, prior_yaw: float,
             search_radius_m: float | None = None, yaw_range_deg: float | None = None) -> Registration:
        """Match a BEV (colour ``(3, X, Y)``, weight ``(X, Y)``, body frame) around the prior (world
        m, rad) over x, y in [-r, r] and yaw in [-a, a] deg (default: the configured maxima)."""
        cfg = self.cfg
        radius = cfg.search_radius_m if search_radius_m is None else float(search_radius_m)
        yaw_range = cfg.yaw_range_deg if yaw_range_deg is None else float(yaw_range_deg)
        prior_xy = np.asarray(prior_xy, np.float64).reshape(2)
        coverage = float((weight > 0.5).mean())
        if coverage < cfg.min_coverage:
            return Registration.rejected(stamp, prior_xy, prior_yaw, f"coverage {coverage:.2f} < {cfg.min_coverage}")
        side = cfg.grid.shape[0]
        target_px = side + 2 * int(math.ceil(radius / self.cell))
        n_yaw = 2 * int(math.ceil(yaw_range / cfg.yaw_step_deg)) + 1
        yaws = np.asarray(wrap_angle(prior_yaw + np.deg2rad(np.linspace(-yaw_range, yaw_range, n_yaw))), np.float64)
        target, target_mask = target_crop(self.map, prior_xy, target_px, self.cell)
        scores = ncc_volume(colour, weight, target, target_mask, yaws, cfg.min_overlap)
        diag = RegistrationDiagnostics(scan=ScanVolume(scores, "map", prior_xy, yaws, self.cell, bev=(colour, weight)))
        if not np.isfinite(scores).any():
            return Registration.rejected(stamp, prior_xy, prior_yaw, "no offset overlaps the map enough", diag)
        # offset u puts the template centre on target index u + (S-1)/2, a world offset of
        # (index + 0.5 - target_px/2) cells from the prior (east for u, north for v)
        centre = (side - 1) / 2.0
        xs = prior_xy[0] + (np.arange(scores.shape[1]) + centre + 0.5 - target_px / 2) * self.cell
        ys = prior_xy[1] + (np.arange(scores.shape[2]) + centre + 0.5 - target_px / 2) * self.cell
        st = volume_stats(scores, xs, ys, yaws, cfg.temperature, top_k=8, nms_radius=int(round(2.0 / self.cell)))
        return self.verdict(stamp, st, coverage, radius, yaw_range, diag)  # the same verdict as ClassicalMatcher's
