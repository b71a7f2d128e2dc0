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
        best = float(st.peak_score[0])
        second = float(st.peak_score[1]) if len(st.peak_score) > 1 else -1.0
        floor = np.eye(2) * cfg.covariance_floor_m**2
        sigma_max = float(np.sqrt(np.linalg.eigvalsh(st.cov + floor).max()))
        reason = "ok"
        if best < cfg.min_peak_ncc:
            reason = f"peak ncc {best:.3f} < {cfg.min_peak_ncc}"
        elif best - second < cfg.min_peak_margin:
            reason = f"ambiguous: peak margin {best - second:.3f} < {cfg.min_peak_margin}"
        elif sigma_max > cfg.max_sigma_m:
            reason = f"spread {sigma_max:.1f} m > {cfg.max_sigma_m} m"
        return Registration(
            stamp=float(stamp), x=float(st.mean[0]), y=float(st.mean[1]), yaw=float(st.yaw_mean),
            covariance=cfg.covariance_scale * st.cov + floor,
            yaw_variance=float(st.yaw_var) + math.radians(cfg.yaw_step_deg) ** 2 / 12,
            score=best, accepted=reason == "ok", reason=reason,
            extras={"coverage": coverage, "second_peak": second, "peak_xyyaw": st.peak_xyyaw[0].tolist(), "sigma_max": sigma_max,
                    "search_radius_m": radius, "yaw_range_deg": yaw_range},
            diagnostics=diag,
        )
