"""Step 2 of the learned matching, the fine scan (AeroBEVFine): ``FineScanner`` and ``FineWindow``.

Around each coarse match (or the estimate, when tracking), robot-aligned chips at offsets ``x, y``
in ``[-G/2, G/2]`` every ``fine_step_m`` (1 m) and at yaws ``theta`` in ``[-20, 20]`` degrees
around the yaw estimate are scored by ``E_AF . E_G``. ``theta = 0`` gives the position volume; the
rotated volumes are the paper's outlier test (the unrotated peak must beat them by
``min_yaw_contrast``, ``assess``).

Two ways to compute the fine scores:

* ``fine_mode="chips"`` (default) — the paper's: every chip is cut by the Rust map kernels and
  encoded by the fine network in batches. The rotated yaws are only scored around the unrotated
  peak (``rotated_scope="peak"``: all the outlier test reads), which keeps a tracking registration
  to about 100-300 chips.
* ``fine_mode="dense"`` (beyond the paper) — the fine backbone runs once per (window, yaw)
  on one rotated crop that holds every chip of the window; the embedding head (``grid x grid``
  average pooling + linear) is then a box filter followed by a dilated convolution over the
  feature map, which gives the un-normalised embedding of the chip at every feature-lattice offset
  at once; it is interpolated (linearly, like the head itself) to the ``fine_step_m`` lattice and
  L2-normalised. It equals the chips mode for a translation-equivariant backbone (tested), but a
  CNN with zero padding encodes where the chip's border is, and a network trained on isolated chips
  uses that: with the shipped model the dense volumes localise far worse than the chips (a chip's
  border sees zeros, a crop's sees the neighbours). It is only for a fine network trained for it.

Heading rescan (``yaw_mode="estimate"``, see ``assess`` for the measurement): when the softmax
mean over the rotated chips near the peak is more than ``yaw_rescan_deg`` from the prior's
heading, the position volume is rescanned at the nearest scanned yaw, so a drifting odometry
heading no longer rotates every scan.

Chip cache (chips mode): the aerial side is static, so chip embeddings are kept in an LRU keyed by
(yaw bin, lattice point). For that the scanned yaws are rounded to ``cache_yaw_bin_deg`` and each
yaw's lattice is anchored to the world (its centre snapped to the 1 m grid of that yaw's frame):
consecutive tracking windows then share most of their chips.

Frames: chips and crops use the BEV layout of ``rust/src/lib.rs`` (axis 1 = the chip's forward
+x, axis 2 = its left +y); a lattice offset ``(du, dv)`` of a window at yaw ``psi`` is the world
offset ``R(psi) (du, dv)``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ...backends import EmbeddingBackend
from ...errors import ConfigError
from ...maps import AerialMap
from ...maps.chips import cut_chips
from ...types import wrap_angle
from ..chips import chip_geometry
from .assess import yaw_softmax
from .config import LearnedConfig
from .ground import as_numpy

__all__ = ["FineScanner", "FineWindow"]


@dataclass
class FineWindow:
    """One fine scan: world lattice points and scores per scanned yaw."""

    center: np.ndarray  #: (2,) robot position at the window centre, world m
    weight: float  #: coarse weight of this window
    yaws: np.ndarray  #: (R,) absolute yaws, rad (index 0: the yaw estimate itself)
    points: np.ndarray  #: (R, U, V, 2) robot positions of the lattice, world m
    scores: np.ndarray  #: (R, U, V) E_AF . E_G


class FineScanner:
    """Fine windows of ``E_AF . E_G`` scores around a position, with the chip cache (module doc).

    ``temperature``: the softmax temperature of the heading measurement that decides a rescan."""

    def __init__(self, aerial_map: AerialMap, backend: EmbeddingBackend, cfg: LearnedConfig, temperature: float) -> None:
        self.map = aerial_map
        self.backend = backend
        self.cfg = cfg
        self.temperature = temperature
        mcfg = backend.cfg
        self.geometry = chip_geometry(mcfg)
        self._cache: OrderedDict | None = OrderedDict() if cfg.chip_cache > 0 and cfg.fine_mode == "chips" else None
        self._yaw_bin = math.radians(cfg.cache_yaw_bin_deg)
        self.cache_hits = self.cache_misses = 0  #: chip embeddings served from / added to the cache
        s = self.geometry.size_px
        if cfg.fine_mode == "dense":
            if type(backend).fine_dense is EmbeddingBackend.fine_dense:
                raise ConfigError(f"LearnedConfig.fine_mode: 'dense' needs the torch backend, not {backend.name}; use fine_mode='chips'")
            self._stride = int(backend.fine_stride)
            grid = int(mcfg.fine.head_grid)
            if s % (self._stride * grid) != 0:
                raise ConfigError(f"LearnedConfig.fine_mode: 'dense' needs the chip size {s} to be a multiple of the fine backbone "
                                  f"stride x head grid ({self._stride} x {grid}); use fine_mode='chips'")
            self._block = s // self._stride // grid

    def chips(self, centers_xy: np.ndarray, yaws: np.ndarray, size_px: int) -> np.ndarray:
        """Robot-aligned chips [N x 3 x S x S] float32 in [0, 1] for robot positions (N, 2) and yaws (N,)."""
        return cut_chips(self.map, self.geometry, centers_xy, yaws, size_px)

    def _lattice(self, radius: float) -> np.ndarray:
        k = int(math.floor(radius / self.cfg.fine_step_m + 1e-9))
        return np.arange(-k, k + 1) * self.cfg.fine_step_m

    def window(self, e_g: np.ndarray, center: np.ndarray, yaw: float, radius: float, weight: float = 1.0) -> FineWindow:
        """Fine scores on the ``fine_step_m`` lattice within ``radius`` of ``center`` (world m), at
        every scanned yaw around ``yaw`` (rad)."""
        yaws = wrap_angle(yaw + self.cfg.yaw_offsets())
        a = self._lattice(radius)
        du, dv = np.meshgrid(a, a, indexing="ij")
        center = np.asarray(center, dtype=np.float64).reshape(2)
        if self._cache is not None:
            yaws = self._yaw_bin * np.round(yaws / self._yaw_bin)
            centers = self._snap(center, yaws)
        else:
            centers = np.repeat(center[None], len(yaws), axis=0)
        c, s = np.cos(yaws)[:, None, None], np.sin(yaws)[:, None, None]
        cx, cy = centers[:, 0, None, None], centers[:, 1, None, None]
        pts = np.stack([cx + c * du - s * dv, cy + s * du + c * dv], axis=-1)  # (R, U, V, 2)
        if self.cfg.fine_mode == "chips" and self.cfg.rotated_scope == "peak" and len(yaws) > 1:
            scores = np.full(pts.shape[:3], -np.inf)
            scores[0] = self.chip_scores(e_g, pts[:1], yaws[:1])[0]
            iu, iv = np.unravel_index(int(np.argmax(scores[0])), scores[0].shape)
            us = slice(max(iu - 1, 0), iu + 2)
            vs = slice(max(iv - 1, 0), iv + 2)
            near = pts[1:, us, vs]
            scores[1:, us, vs] = self.chip_scores(e_g, near, yaws[1:])
            if self.cfg.yaw_mode == "estimate":
                off, _ = yaw_softmax(yaws, scores[:, us, vs].reshape(len(yaws), -1).max(axis=1), self.temperature)
                if abs(off) > math.radians(self.cfg.yaw_rescan_deg):
                    # the heading is off by more than the fine network's yaw plateau: scan the whole
                    # volume at the scanned yaw nearest the measurement; it becomes the position volume
                    rb = int(np.argmin(np.abs(wrap_angle(yaws - (yaws[0] + off)))))
                    scores[rb] = self.chip_scores(e_g, pts[rb : rb + 1], yaws[rb : rb + 1])[0]
                    order = [rb] + [r for r in range(len(yaws)) if r != rb]
                    yaws, pts, scores = yaws[order], pts[order], scores[order]
        elif self.cfg.fine_mode == "chips":
            scores = self.chip_scores(e_g, pts, yaws)
        else:
            scores = self.dense_scores(e_g, center, yaws, a)
        return FineWindow(np.asarray(center, dtype=np.float64), float(weight), np.asarray(yaws), pts, scores)

    def _snap(self, center: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        """(R, 2) window centres: ``center`` snapped, per yaw, to the ``fine_step_m`` grid of that
        yaw's frame, so that every window at that yaw lies on one world-fixed lattice."""
        c, s = np.cos(yaws), np.sin(yaws)
        st = self.cfg.fine_step_m
        u = st * np.round((c * center[0] + s * center[1]) / st)
        v = st * np.round((-s * center[0] + c * center[1]) / st)
        return np.stack([c * u - s * v, s * u + c * v], axis=1)

    def _keys(self, flat: np.ndarray, fy: np.ndarray) -> list[tuple[int, int, int]] | None:
        """Cache keys (yaw bin, lattice u, lattice v) of the chips, or None when some chip is off
        the world-anchored lattice (then nothing is cached)."""
        kb = np.round(fy / self._yaw_bin)
        c, s = np.cos(kb * self._yaw_bin), np.sin(kb * self._yaw_bin)
        st = self.cfg.fine_step_m
        u = (c * flat[:, 0] + s * flat[:, 1]) / st
        v = (-s * flat[:, 0] + c * flat[:, 1]) / st
        ku, kv = np.round(u), np.round(v)
        if not (np.allclose(fy, kb * self._yaw_bin, atol=1e-9) and np.allclose(u, ku, atol=1e-6) and np.allclose(v, kv, atol=1e-6)):
            return None
        n_bins = int(round(2 * math.pi / self._yaw_bin))
        return list(zip((kb.astype(np.int64) % n_bins).tolist(), ku.astype(np.int64).tolist(), kv.astype(np.int64).tolist()))

    def _encode(self, flat: np.ndarray, fy: np.ndarray) -> np.ndarray:
        out = []
        for i in range(0, len(flat), self.cfg.chip_batch):
            chips = self.chips(flat[i : i + self.cfg.chip_batch], fy[i : i + self.cfg.chip_batch], self.geometry.size_px)
            out.append(self.backend.encode_fine(chips))
        return np.concatenate(out) if out else np.zeros((0, self.backend.cfg.fine.embedding_dim), dtype=np.float32)

    def chip_scores(self, e_g: np.ndarray, pts: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        """Chips mode: ``E_AF . E_G`` (R, U, V) of the chips at lattice points ``pts`` (R, U, V, 2)
        and yaws (R,), through the cache."""
        r, u, v, _ = pts.shape
        flat = pts.reshape(-1, 2)
        fy = np.repeat(yaws, u * v)
        keys = self._keys(flat, fy) if self._cache is not None else None
        if keys is None:
            emb = self._encode(flat, fy)
        else:
            cache = self._cache
            miss = [i for i, k in enumerate(keys) if k not in cache]
            self.cache_hits += len(keys) - len(miss)
            self.cache_misses += len(miss)
            if miss:
                new = self._encode(flat[miss], fy[miss])
                for i, e in zip(miss, new):
                    cache[keys[i]] = e.copy()
            emb = np.stack([cache[k] for k in keys])
            for k in keys:
                cache.move_to_end(k)
            while len(cache) > self.cfg.chip_cache:
                cache.popitem(last=False)
        return (emb @ as_numpy(e_g)).reshape(r, u, v).astype(np.float64)

    def dense_scores(self, e_g: np.ndarray, center: np.ndarray, yaws: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Dense mode: ``E_AF . E_G`` (R, U, V) on the lattice offsets ``a`` around ``center`` at
        each yaw, from one crop per yaw (module doc)."""
        st = self._stride
        step_m = st * self.geometry.resolution  # metres between feature-lattice offsets
        m = int(math.ceil(abs(a).max() / step_m - 1e-9)) if len(a) else 0
        size = self.geometry.size_px + 2 * m * st
        crops = self.chips(np.repeat(np.asarray(center, dtype=np.float64)[None], len(yaws), axis=0), yaws, size)
        # interpolate to the metric lattice: offset o metres is feature-lattice index m + o / step_m
        idx = (a / step_m / max(m, 1e-9)).astype(np.float32) if m > 0 else np.zeros(len(a), dtype=np.float32)
        emb = self.backend.fine_dense(crops, self._block, idx)  # (R, D, U, V), L2-normalised
        return np.einsum("rduv,d->ruv", emb, as_numpy(e_g)).astype(np.float64)
