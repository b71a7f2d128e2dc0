"""``LearnedMatcher``: the coarse search, the fine scan and the assessment composed into one
``Matcher`` (see ``bevloc.matching.learned`` for the method)."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ...backends import EmbeddingBackend, as_backend
from ...errors import OutOfBoundsError
from ...maps import AerialMap
from ...types import Estimate, Registration
from ..volume import paper_weights
from .assess import assess, covariance_floor, fuse_windows
from .coarse import CoarseSearch
from .config import LearnedConfig, learned_temperature
from .fine import FineScanner, FineWindow
from .ground import LearnedGround

__all__ = ["LearnedMatcher"]


class LearnedMatcher:
    """Registers ``E_G`` against the aerial map around a prior with the coarse and fine networks.

    ``temperature``: the checkpoint's calibrated one, used when ``cfg.temperature`` is None
    (``learned_temperature``)."""

    def __init__(self, aerial_map: AerialMap, model: EmbeddingBackend | object, cfg: LearnedConfig | None = None,
                 temperature: float | None = None) -> None:
        self.map = aerial_map
        self.backend = as_backend(model)
        self.cfg = cfg or LearnedConfig()
        self.temperature = learned_temperature(self.cfg, temperature)
        self.search = CoarseSearch(aerial_map, self.backend, self.cfg)
        self.fine = FineScanner(aerial_map, self.backend, self.cfg, self.temperature)
        self.geometry = self.fine.geometry  #: the fine chips' ``ChipGeometry``
        self.cell_m = self.search.cell_m

    # -- Matcher --------------------------------------------------------------------------------
    def register(self, window: LearnedGround, prior: Estimate) -> Registration:
        """Match the window's ``E_G`` around ``prior`` (``Matcher``): refused when the estimate
        lies outside the map; timings "ground_window" (the embedding) and "register"."""
        xy = np.array([prior.x, prior.y])
        if not self.map.contains(xy[None])[0]:
            return Registration.rejected(prior.stamp, xy, prior.yaw, "estimate outside the map")
        t0 = time.perf_counter()
        e_g = window.embedding()
        t1 = time.perf_counter()
        reg = self.register_embedding(prior.stamp, e_g, window.coverage(), xy, prior.yaw, prior.covariance[:2, :2])
        seconds = {"ground_window": t1 - t0, "register": time.perf_counter() - t1}
        return replace(reg, diagnostics=replace(reg.diagnostics, seconds=seconds))

    def cache_stats(self) -> dict[str, int]:
        """Chip embeddings served from / added to the fine chip cache (``Matcher``)."""
        return {"hits": self.fine.cache_hits, "misses": self.fine.cache_misses}

    # -- the steps ------------------------------------------------------------------------------
    def coarse(self, e_g: np.ndarray, prior_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres (M, 2) m and scores (M,) of the coarse crop around ``prior_xy`` (``CoarseSearch``)."""
        return self.search.scores(e_g, prior_xy)

    def fine_window(self, e_g: np.ndarray, center: np.ndarray, yaw: float, radius: float, weight: float = 1.0) -> FineWindow:
        """The fine window within ``radius`` of ``center`` at the yaws around ``yaw`` (``FineScanner``)."""
        return self.fine.window(e_g, center, yaw, radius, weight)

    def windows(self, e_g: np.ndarray, prior_xy: np.ndarray, prior_yaw: float, prior_sigma: float | None) -> tuple[list[FineWindow], str]:
        """The fine windows to scan for this prior, and "tracking" or "coarse" (``coarse`` module doc)."""
        cfg = self.cfg
        if cfg.coarse == "tracking" and prior_sigma is not None and prior_sigma <= cfg.track_sigma_m:
            radius = min(cfg.max_track_radius_m, max(cfg.min_track_radius_m, 3.0 * prior_sigma + cfg.track_margin_m))
            return self._on_map([(prior_xy, radius, 1.0)], e_g, prior_yaw), "tracking"
        centers, scores = self.coarse(e_g, prior_xy)
        order = np.argsort(-scores)[: cfg.top_k]
        order = order[np.isfinite(scores[order])]
        w = paper_weights(len(order), cfg.top3_mass) if len(order) else np.zeros(0)
        half = cfg.fine_half_width_m if cfg.fine_half_width_m is not None else self.cell_m / 2
        return self._on_map([(centers[i], half, float(wk)) for i, wk in zip(order, w)], e_g, prior_yaw), "coarse"

    def _on_map(self, specs: list[tuple[np.ndarray, float, float]], e_g: np.ndarray, yaw: float) -> list[FineWindow]:
        """The fine windows of ``(centre, radius, weight)`` whose centre and chips lie on the map: near
        the map's edge part of a window's lattice can reach past it, and such a window is left out
        (when none is left, the registration is refused as having no cell on the map)."""
        wins = []
        for center, radius, weight in specs:
            if not self.map.contains(np.asarray(center)[None])[0]:
                continue
            try:
                wins.append(self.fine_window(e_g, center, yaw, radius, weight))
            except OutOfBoundsError:
                continue
        return wins

    def floor(self, yaw: float) -> np.ndarray:
        """The covariance floor (2, 2) m^2 at heading ``yaw`` (``assess.covariance_floor``)."""
        return covariance_floor(self.cfg, yaw)

    def fuse(self, wins: list[FineWindow], temperature: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Mean, covariance and unobserved axes of the windows at ``temperature`` (``assess.fuse_windows``)."""
        return fuse_windows(wins, temperature, self.cfg)

    def register_embedding(self, stamp: float, e_g: np.ndarray, coverage: float, prior_xy: np.ndarray, prior_yaw: float,
                           prior_cov: np.ndarray | None = None) -> Registration:
        """Match ``E_G`` [D] around the prior (world m, rad; covariance (2, 2) m^2 or None = lost)."""
        cfg = self.cfg
        prior_xy = np.asarray(prior_xy, dtype=np.float64).reshape(2)
        if coverage < cfg.min_coverage:
            return Registration.rejected(stamp, prior_xy, prior_yaw, f"coverage {coverage:.2f} < {cfg.min_coverage}")
        sigma = None
        if prior_cov is not None and np.all(np.isfinite(prior_cov)):
            sigma = math.sqrt(max(float(np.linalg.eigvalsh(np.asarray(prior_cov)[:2, :2]).max()), 0.0))
        wins, how = self.windows(e_g, prior_xy, prior_yaw, sigma)
        return self.assess(stamp, wins, how, coverage, prior_xy, prior_yaw)

    def assess(self, stamp: float, wins: list[FineWindow], how: str, coverage: float, prior_xy: np.ndarray,
               prior_yaw: float) -> Registration:
        """The registration the scanned ``wins`` give (``windows``' output): fusion, the outlier
        tests and the diagnostics (``assess.assess``)."""
        return assess(self.cfg, self.temperature, stamp, wins, how, coverage, prior_xy, prior_yaw, self.geometry)
