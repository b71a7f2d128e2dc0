"""Learned mode: the paper's coarse-to-fine matching with the BEVLoc networks (§III-E).

1. **Coarse** (AeroBEV): the map-aligned crop of ``cells_per_axis`` x ``cells_per_axis`` cells
   around the *current estimate* (never the ground truth) is encoded cell by cell into ``E_AC``;
   the ``top_k`` cells by ``E_AC . E_G`` are the coarse matches, weighted with the paper's rule
   (the best three carry 70 %).
2. **Fine** (AeroBEVFine): around each coarse match, robot-aligned chips at offsets ``x, y`` in
   ``[-G/2, G/2]`` every ``fine_step_m`` (1 m) and at yaws ``theta`` in ``[-20, 20]`` degrees around
   the yaw estimate are scored by ``E_AF . E_G``. ``theta = 0`` gives the position volume; the rotated
   volumes are the paper's outlier test (the unrotated peak must beat them by ``min_yaw_contrast``).
3. The volumes become one distribution over world positions: ``p ∝ w_k exp(score / T)`` over every
   cell's window, with ``T`` the temperature calibrated on the validation split
   (``bevloc.train.calibrate``); its mean is the registration and
   ``Sigma = sum_i p_i (x_i - mu)(x_i - mu)^T`` (plus a floor) its covariance, in the world frame.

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

Heading (beyond the paper, ``yaw_mode="estimate"``, the default): the rotated chips near the peak
also measure the yaw. The trained fine network scores every chip within about 8 degrees of the
true heading alike and falls off steeply beyond 10 degrees, so the softmax mean over the scanned
yaws (+-30 degrees every 5 by default) is the centre of that plateau; when it is more than
``yaw_rescan_deg`` from the prior's heading, the position volume is rescanned at the nearest
scanned yaw, so a drifting odometry heading no longer rotates every scan. The registration reports
that yaw; only with ``yaw_factor`` does it carry a variance and become a yaw factor in the fusion
(on by default, see ``LearnedConfig.yaw_factor``). ``yaw_mode="test"`` is the paper's: the
rotated chips only reject.

Unobserved axes (beyond the paper, ``ridge_ratio``): along a trail the fine scores often do not
fall off inside the window, so the softmax mean along the trail is the window's centre, i.e. the
prior, and its spread is only the window's size; fused at 5 Hz, such registrations hold the
estimate where it already is. An axis of the covariance whose variance reaches ``ridge_ratio`` of
a uniform distribution's over the scanned extent is marked unobserved and given ``ridge_sigma_m``:
the registration then constrains the position across the trail only, as a degenerate scan match
does (Zhang et al., "On degeneracy of optimization-based state estimation problems", ICRA 2016).
With both axes unobserved it is rejected ("flat").

Outlier tests: the paper's rotated-chip test (in estimate mode it counts only yaws beyond the
plateau), a second mode (a local maximum at least ``mode_separation_m`` away, separated from the
peak by a valley, scoring within ``min_peak_margin`` of it), the spread (``max_sigma_m``) and,
optionally, a peak on the window's border (``reject_edge_peak``).

Chip cache (chips mode): the aerial side is static, so chip embeddings are kept in an LRU keyed by
(yaw bin, lattice point). For that the scanned yaws are rounded to ``cache_yaw_bin_deg`` and each
yaw's lattice is anchored to the world (its centre snapped to the 1 m grid of that yaw's frame):
consecutive tracking windows then share most of their chips.

Tracking (beyond the paper, on by default): when the estimate is confident (largest position
std-dev at most ``track_sigma_m``) the coarse step is skipped and one window is scanned around the
estimate, with a radius of 3 sigma plus a margin, clipped to [``min_track_radius_m``,
``max_track_radius_m``] (as the classical mode); a lost track uses the full coarse-to-fine search. ``coarse="always"`` runs the paper's search at every registration.

Frames: chips and crops use the BEV layout of ``rust/src/lib.rs`` (axis 1 = the chip's forward
+x, axis 2 = its left +y); a lattice offset ``(du, dv)`` of a window at yaw ``psi`` is the world
offset ``R(psi) (du, dv)``.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..backends import EmbeddingBackend, as_backend
from ..errors import ConfigError
from ..maps import AerialMap
from ..maps.tiling import extract_cells
from .chips import chip_geometry, cut_chips, to_chw
from ..types import Registration, wrap_angle
from .volume import paper_weights

__all__ = ["LearnedConfig", "LearnedGround", "LearnedMatcher", "FineWindow"]

#: temperature used when neither the config nor the checkpoint carries a calibrated one
DEFAULT_TEMPERATURE = 0.05


@dataclass(frozen=True)
class LearnedConfig:
    """Settings of the learned coarse-to-fine registration (paper values where it gives them)."""

    cells_per_axis: int = 5  #: coarse crop side in cells (a cell = the ground BEV's footprint)
    top_k: int = 3  #: coarse matches refined by the fine scan
    top3_mass: float = 0.7  #: weight share of the best three coarse matches (paper: 70 %)
    coarse: Literal["tracking", "always"] = "tracking"  #: skip the coarse step while confident
    track_sigma_m: float = 5.0  #: "confident": largest position std-dev at most this, m
    track_margin_m: float = 2.0  #: tracking window radius = 3 sigma + this, m
    min_track_radius_m: float = 4.0  #: smallest tracking window radius, m
    max_track_radius_m: float = 8.0  #: largest tracking window radius, m (a wider need means "lost")
    fine_half_width_m: float | None = None  #: fine scan half-width around a coarse match; None = G/2
    fine_step_m: float = 1.0  #: fine lattice step (paper: 1 m)
    #: rotated volumes at +-this (paper: [-20, 20]); wider by default because with
    #: yaw_mode="estimate" the range bounds the heading correction one registration can measure
    #: (development set, GPS first: APE pooled 13.3 m at 20, 7.2 m at 30, 7.2 m at 40)
    yaw_range_deg: float = 30.0
    yaw_step_deg: float = 5.0  #: step between the scanned yaws (the paper's test needs only +-10, +-20; the estimate is finer at 5)
    fine_mode: Literal["dense", "chips"] = "chips"  #: how fine scores are computed (module doc)
    #: where the rotated yaws are scored: "peak" = the 3 x 3 lattice points around the unrotated
    #: peak (all the outlier test reads; chips mode only), "full" = whole volumes (the paper)
    rotated_scope: Literal["peak", "full"] = "peak"
    chip_batch: int = 256  #: chips per forward pass in chips mode
    #: chips mode: aerial chip embeddings ``E_AF`` kept between registrations (0 = none). The map is
    #: static, so with the lattice anchored in the world (below) consecutive tracking windows share
    #: most chips and only the new ones are encoded (an LRU of this many; ~0.5 kB each)
    chip_cache: int = 50000
    #: with the cache, scanned yaws are rounded to multiples of this and each yaw's lattice is
    #: anchored to the world (its centre snapped to the ``fine_step_m`` grid of that yaw's frame), deg
    cache_yaw_bin_deg: float = 2.5
    temperature: float | None = None  #: softmax temperature; None = the checkpoint's calibration
    #: share of BEV pillars with data (any window frame; the lifting samples one depth per feature
    #: cell, so a frame fills only a few per cent of the 107 x 107 grid) needed to register
    min_coverage: float = 0.01
    min_yaw_contrast: float = 0.0  #: unrotated peak minus the best rotated score near it
    #: what the rotated scores near the peak are for: "test" = the paper's outlier test only (a
    #: rotated chip beating the unrotated peak rejects the registration, whose yaw is the prior's);
    #: "estimate" (beyond the paper) = they also measure the heading: when a rotated yaw beats the
    #: unrotated peak, its whole volume is scanned and becomes the position volume, and the
    #: registration reports yaw = the softmax mean over the scanned yaws near the peak, with its
    #: variance plus ``yaw_sigma_floor_deg`` (so a drifting odometry heading can be corrected)
    yaw_mode: Literal["test", "estimate"] = "estimate"
    #: with yaw_mode="estimate": also hand the measured yaw to the fusion (``yaw_variance`` set, a
    #: yaw factor when ``FusionConfig.use_registration_yaw``). The shipped model's yaw measurement
    #: is pulled towards the prior's heading (on the validation split a 20 deg heading error is
    #: measured as about 15 deg), but it still corrects a drifting odometry heading: development
    #: set, GPS first, APE pooled 5.28 m without it, 5.10 m with it (and 4.98 m with ``ridge_ratio``,
    #: whose across-trail constraints need the heading). False: the measurement only picks the
    #: yaw of the position volume (the rescan)
    yaw_factor: bool = True
    yaw_sigma_floor_deg: float = 5.0  #: std-dev added to the yaw measurement (the rotation loss's +-10 deg plateau)
    #: rescan the position volume at the measured yaw when it is this far from the prior's, deg
    yaw_rescan_deg: float = 7.5
    #: best score minus the second *mode*: the best local maximum (3 x 3 lattice neighbourhood) of
    #: any window more than ``mode_separation_m`` from the best point and separated from it by a
    #: valley (``mode_valley``). A smooth single hill is
    #: unambiguous however flat (its flatness is in the covariance); two hills are not.
    min_peak_margin: float = 0.01
    #: a second local maximum this far from the best is another mode, m: twice the fine loss's
    #: positive radius tau_d (3 m), since training makes every chip within tau_d score alike
    mode_separation_m: float = 6.0
    #: a second local maximum is another mode only when a valley separates it from the best: on
    #: the straight line between them (same window) the scores fall at least this far below the
    #: lower of the two. Ripples along one broad ridge (a trail) are not two modes: on the
    #: validation split, counting them rejected 50 of 60 registrations, which were more accurate
    #: than the 9 kept (``scripts/val_registration_errors.py``); 0 counts every far maximum
    mode_valley: float = 0.1
    max_sigma_m: float = 6.0  #: reject when the covariance's largest std-dev exceeds this, m
    #: an axis of the volume's covariance is *unobserved* when its variance is at least this share
    #: of a uniform distribution's over the scanned extent along it (``r^2 / 3`` for half-extent
    #: ``r``): the scores do not fall off inside the window (a trail scores alike along its
    #: length), so the softmax mean on that axis is only the window's centre, i.e. the prior.
    #: Such an axis gets ``ridge_sigma_m`` (the registration constrains the other axis only,
    #: like a degenerate scan match); both axes unobserved rejects. 0 = off. Development set (GPS
    #: first, with ``yaw_factor``): APE pooled 5.10 m without, 4.98 m at 0.5
    ridge_ratio: float = 0.5
    ridge_sigma_m: float = 50.0  #: std-dev given to an unobserved axis, m
    #: reject when the best score lies on the border of its window's lattice: the scores still rise
    #: beyond the scanned area (typically a ridge along a trail), so the window may not contain the
    #: match. Off by default: on the development set (GPS first) it rejected about half of the
    #: registrations and raised the pooled APE from 7.2 m to 21.6 m
    reject_edge_peak: bool = False
    covariance_floor_m: float = 0.75  #: std-dev added in quadrature (lattice step, residual bias)
    #: extra std-dev along the robot's forward axis, in quadrature: the ground BEV is a forward
    #: wedge, so the fine scores change less along-track than across it and the peak's along-track
    #: error is the larger one (``scripts/val_registration_errors.py`` measures both on the
    #: validation split), m
    along_track_floor_m: float = 0.0
    #: multiplies the reported covariance and yaw variance (not the tests): registrations a fraction
    #: of a second apart match overlapping frame windows against the same map, so a wrong match
    #: repeats for seconds, while the fusion treats every registration as independent; about the
    #: number of consecutive registrations that share an error
    covariance_inflation: float = 1.0

    def __post_init__(self) -> None:
        if self.cells_per_axis < 1 or self.top_k < 1 or self.top_k > self.cells_per_axis**2:
            raise ConfigError(f"LearnedConfig: need cells_per_axis >= 1 and 1 <= top_k <= cells_per_axis^2, got {self.cells_per_axis}, {self.top_k}")
        if not (self.fine_step_m > 0 and self.yaw_step_deg > 0 and self.yaw_range_deg >= 0):
            raise ConfigError("LearnedConfig: fine_step_m and yaw_step_deg must be > 0, yaw_range_deg >= 0")
        if self.temperature is not None and not self.temperature > 0:
            raise ConfigError(f"LearnedConfig.temperature: must be > 0, got {self.temperature}")
        if self.coarse not in ("tracking", "always") or self.fine_mode not in ("dense", "chips") or self.rotated_scope not in ("peak", "full"):
            raise ConfigError(f"LearnedConfig: coarse in {{tracking, always}}, fine_mode in {{dense, chips}}, got {self.coarse}, {self.fine_mode}")
        if self.chip_cache < 0 or not self.cache_yaw_bin_deg > 0:
            raise ConfigError(f"LearnedConfig: chip_cache >= 0 and cache_yaw_bin_deg > 0, got {self.chip_cache}, {self.cache_yaw_bin_deg}")
        if not (self.covariance_floor_m >= 0 and self.along_track_floor_m >= 0 and self.covariance_inflation >= 1):
            raise ConfigError("LearnedConfig: covariance_floor_m and along_track_floor_m must be >= 0 and covariance_inflation >= 1, got "
                              f"{self.covariance_floor_m}, {self.along_track_floor_m}, {self.covariance_inflation}")
        if not (0.0 <= self.ridge_ratio <= 1.0 and self.ridge_sigma_m > 0):
            raise ConfigError(f"LearnedConfig: need 0 <= ridge_ratio <= 1 and ridge_sigma_m > 0, got {self.ridge_ratio}, {self.ridge_sigma_m}")
        if self.yaw_mode not in ("test", "estimate") or not self.yaw_sigma_floor_deg >= 0:
            raise ConfigError(f"LearnedConfig: yaw_mode in {{test, estimate}} and yaw_sigma_floor_deg >= 0, got {self.yaw_mode}, {self.yaw_sigma_floor_deg}")

    def yaw_offsets(self) -> np.ndarray:
        """Scanned yaw offsets (rad), 0 first."""
        n = int(math.floor(self.yaw_range_deg / self.yaw_step_deg + 1e-9))
        deg = [0.0] + [s * k * self.yaw_step_deg for k in range(1, n + 1) for s in (-1.0, 1.0)]
        return np.deg2rad(np.asarray(deg))


def _np(x) -> np.ndarray:
    """A numpy array of ``x`` (a torch tensor is detached and moved to the CPU; torch is never imported)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


class LearnedGround:
    """The ground side online: one lifted BEV per frame (computed when the frame arrives), the
    last ``GroundConfig.frames`` of them stacked into ``E_G`` on demand.

    ``model``: an ``EmbeddingBackend`` (``bevloc.backends``) or a ``BEVLocModel`` (wrapped in the
    torch backend)."""

    def __init__(self, model: EmbeddingBackend | object) -> None:
        self.backend = as_backend(model)
        self._frames: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=self.backend.cfg.ground.frames)

    def __len__(self) -> int:
        return len(self._frames)

    def ready(self) -> bool:
        return len(self._frames) == self._frames.maxlen

    def add(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray, odom: np.ndarray) -> None:
        """rgb (H, W, 3) uint8, depth (H, W) float32 m, K (3, 3), T_base_cam (4, 4), odom (3,)."""
        bev, occ = self.backend.frame_bev(rgb, depth, np.asarray(K), np.asarray(T_base_cam))
        self._frames.append((bev, np.asarray(odom, dtype=np.float64), occ))

    def coverage(self) -> float:
        """Share of pillars with data in any frame of the window (each in its own frame)."""
        if not self._frames:
            return 0.0
        occ = np.stack([o for _, _, o in self._frames]).any(axis=0)
        return float(occ.mean())

    def embedding(self) -> np.ndarray:
        """E_G [D] float32 of the current window (needs ``ready()``)."""
        bevs = np.stack([b for b, _, _ in self._frames])[None]
        poses = np.stack([p for _, p, _ in self._frames])[None]
        return self.backend.encode_ground(bevs, poses)[0]


@dataclass
class FineWindow:
    """One fine scan: world lattice points and scores per scanned yaw."""

    center: np.ndarray  #: (2,) robot position at the window centre, world m
    weight: float  #: coarse weight of this window
    yaws: np.ndarray  #: (R,) absolute yaws, rad (index 0: the yaw estimate itself)
    points: np.ndarray  #: (R, U, V, 2) robot positions of the lattice, world m
    scores: np.ndarray  #: (R, U, V) E_AF . E_G


class LearnedMatcher:
    """Registers ``E_G`` against the aerial map around a prior with the coarse and fine networks."""

    def __init__(self, aerial_map: AerialMap, model: EmbeddingBackend | object, cfg: LearnedConfig | None = None,
                 temperature: float | None = None) -> None:
        self.map = aerial_map
        self.backend = as_backend(model)
        self.cfg = cfg or LearnedConfig()
        self.temperature = float(self.cfg.temperature or temperature or DEFAULT_TEMPERATURE)
        mcfg = self.backend.cfg
        self.geometry = chip_geometry(mcfg)
        g = mcfg.ground.grid
        self.cell_m = max(g.shape[0] * g.voxel_size[0], g.shape[1] * g.voxel_size[1])
        self.cell_px = max(1, round(self.cell_m / aerial_map.resolution))
        self.scale = 1.0 / 255.0 if aerial_map.dtype == np.uint8 else 1.0
        self.last_volume: np.ndarray | None = None  #: (R, U, V) scores of the best window, for pictures
        self.last_window: FineWindow | None = None  #: the best window of the latest registration
        self._cache: OrderedDict | None = OrderedDict() if self.cfg.chip_cache > 0 and self.cfg.fine_mode == "chips" else None
        self._yaw_bin = math.radians(self.cfg.cache_yaw_bin_deg)
        self.cache_hits = self.cache_misses = 0  #: chip embeddings served from / added to the cache
        s = self.geometry.size_px
        if self.cfg.fine_mode == "dense":
            if type(self.backend).fine_dense is EmbeddingBackend.fine_dense:
                raise ConfigError(f"LearnedConfig.fine_mode: 'dense' needs the torch backend, not {self.backend.name}; use fine_mode='chips'")
            self._stride = int(self.backend.fine_stride)
            grid = int(mcfg.fine.head_grid)
            self._dense_ok = s % (self._stride * grid) == 0
            self._block = s // self._stride // grid if self._dense_ok else 0
        if self.cfg.fine_mode == "dense" and not self._dense_ok:
            raise ConfigError(f"LearnedConfig.fine_mode: 'dense' needs the chip size {s} to be a multiple of the fine backbone "
                              f"stride x head grid ({self._stride} x {grid}); use fine_mode='chips'")

    # -- pieces ---------------------------------------------------------------------------------
    def _chips(self, centers_xy: np.ndarray, yaws: np.ndarray, size_px: int) -> np.ndarray:
        """Robot-aligned chips [N x 3 x S x S] float32 in [0, 1] for robot positions (N, 2) and yaws (N,)."""
        return cut_chips(self.map, self.geometry, centers_xy, yaws, size_px)

    def coarse(self, e_g: np.ndarray, prior_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres (M, 2) m and scores (M,) ``E_AC . E_G`` of the crop around ``prior_xy``;
        cells mostly off the map score -inf."""
        n = self.cfg.cells_per_axis
        cells = extract_cells(self.map, prior_xy, n * self.cell_px, self.cell_px)
        x = to_chw(cells.images, self.scale)
        scores = (self.backend.encode_coarse(x) @ _np(e_g)).astype(np.float64)
        scores[cells.valid.reshape(len(scores), -1).mean(axis=1) < 0.5] = -np.inf
        return cells.centers, scores

    def _lattice(self, radius: float) -> np.ndarray:
        k = int(math.floor(radius / self.cfg.fine_step_m + 1e-9))
        return np.arange(-k, k + 1) * self.cfg.fine_step_m

    def fine_window(self, e_g: np.ndarray, center: np.ndarray, yaw: float, radius: float, weight: float = 1.0) -> FineWindow:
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
            scores[0] = self._fine_chips(e_g, pts[:1], yaws[:1])[0]
            iu, iv = np.unravel_index(int(np.argmax(scores[0])), scores[0].shape)
            us = slice(max(iu - 1, 0), iu + 2)
            vs = slice(max(iv - 1, 0), iv + 2)
            near = pts[1:, us, vs]
            scores[1:, us, vs] = self._fine_chips(e_g, near, yaws[1:])
            if self.cfg.yaw_mode == "estimate":
                off, _ = self._yaw_softmax(yaws, scores[:, us, vs].reshape(len(yaws), -1).max(axis=1))
                if abs(off) > math.radians(self.cfg.yaw_rescan_deg):
                    # the heading is off by more than the fine network's yaw plateau: scan the whole
                    # volume at the scanned yaw nearest the measurement; it becomes the position volume
                    rb = int(np.argmin(np.abs(wrap_angle(yaws - (yaws[0] + off)))))
                    scores[rb] = self._fine_chips(e_g, pts[rb : rb + 1], yaws[rb : rb + 1])[0]
                    order = [rb] + [r for r in range(len(yaws)) if r != rb]
                    yaws, pts, scores = yaws[order], pts[order], scores[order]
        elif self.cfg.fine_mode == "chips":
            scores = self._fine_chips(e_g, pts, yaws)
        else:
            scores = self._fine_dense(e_g, center, yaws, a)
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
            chips = self._chips(flat[i : i + self.cfg.chip_batch], fy[i : i + self.cfg.chip_batch], self.geometry.size_px)
            out.append(self.backend.encode_fine(chips))
        return np.concatenate(out) if out else np.zeros((0, self.backend.cfg.fine.embedding_dim), dtype=np.float32)

    def _fine_chips(self, e_g: np.ndarray, pts: np.ndarray, yaws: np.ndarray) -> np.ndarray:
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
        return (emb @ _np(e_g)).reshape(r, u, v).astype(np.float64)

    def _fine_dense(self, e_g: np.ndarray, center: np.ndarray, yaws: np.ndarray, a: np.ndarray) -> np.ndarray:
        st = self._stride
        step_m = st * self.geometry.resolution  # metres between feature-lattice offsets
        m = int(math.ceil(abs(a).max() / step_m - 1e-9)) if len(a) else 0
        size = self.geometry.size_px + 2 * m * st
        crops = self._chips(np.repeat(np.asarray(center, dtype=np.float64)[None], len(yaws), axis=0), yaws, size)
        # interpolate to the metric lattice: offset o metres is feature-lattice index m + o / step_m
        idx = (a / step_m / max(m, 1e-9)).astype(np.float32) if m > 0 else np.zeros(len(a), dtype=np.float32)
        emb = self.backend.fine_dense(crops, self._block, idx)  # (R, D, U, V), L2-normalised
        return np.einsum("rduv,d->ruv", emb, _np(e_g)).astype(np.float64)

    # -- registration ---------------------------------------------------------------------------
    def windows(self, e_g: np.ndarray, prior_xy: np.ndarray, prior_yaw: float, prior_sigma: float | None) -> tuple[list[FineWindow], str]:
        """The fine windows to scan for this prior, and "tracking" or "coarse"."""
        cfg = self.cfg
        if cfg.coarse == "tracking" and prior_sigma is not None and prior_sigma <= cfg.track_sigma_m:
            radius = min(cfg.max_track_radius_m, max(cfg.min_track_radius_m, 3.0 * prior_sigma + cfg.track_margin_m))
            return [self.fine_window(e_g, prior_xy, prior_yaw, radius)], "tracking"
        centers, scores = self.coarse(e_g, prior_xy)
        order = np.argsort(-scores)[: cfg.top_k]
        order = order[np.isfinite(scores[order])]
        w = paper_weights(len(order), cfg.top3_mass) if len(order) else np.zeros(0)
        half = cfg.fine_half_width_m if cfg.fine_half_width_m is not None else self.cell_m / 2
        wins = [self.fine_window(e_g, centers[i], prior_yaw, half, float(wk)) for i, wk in zip(order, w)
                if self.map.contains(centers[i][None])[0]]
        return wins, "coarse"

    def floor(self, yaw: float) -> np.ndarray:
        """The covariance floor (2, 2) m^2, world frame, for a registration at heading ``yaw``:
        ``covariance_floor_m`` on both axes plus ``along_track_floor_m`` along the heading."""
        c, s = math.cos(yaw), math.sin(yaw)
        fwd = np.array([c, s])
        return np.eye(2) * self.cfg.covariance_floor_m**2 + np.outer(fwd, fwd) * self.cfg.along_track_floor_m**2

    def fuse(self, wins: list[FineWindow], temperature: float) -> tuple[np.ndarray, np.ndarray, int]:
        """The windows' unrotated volumes as one distribution ``p ∝ w_k exp(score / T)`` over their
        world lattice points -> (mean (2,), covariance (2, 2) + the floor at the first window's
        heading, the number of unobserved axes (``ridge_ratio``)), world frame, m."""
        pts = np.concatenate([w.points[0].reshape(-1, 2) for w in wins])
        sc = np.concatenate([w.scores[0].ravel() for w in wins])
        logw = np.concatenate([np.full(w.scores[0].size, math.log(max(w.weight, 1e-12))) for w in wins])
        logits = sc / temperature + logw
        p = np.exp(logits - logits.max())
        p /= p.sum()
        mu = p @ pts
        d = pts - mu
        cov = (d * p[:, None]).T @ d
        unobserved = 0
        if self.cfg.ridge_ratio > 0:
            lam, vec = np.linalg.eigh(cov)
            for k in range(2):
                proj = d @ vec[:, k]
                half = 0.5 * float(proj.max() - proj.min())
                if half > 0 and lam[k] >= self.cfg.ridge_ratio * half**2 / 3.0:
                    lam[k] = self.cfg.ridge_sigma_m**2
                    unobserved += 1
            cov = (vec * lam) @ vec.T
        return mu, cov + self.floor(float(wins[0].yaws[0])), unobserved

    def register(self, stamp: float, e_g: np.ndarray, coverage: float, prior_xy: np.ndarray, prior_yaw: float,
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
        tests and the diagnostics."""
        cfg = self.cfg
        if not wins:
            return Registration.rejected(stamp, prior_xy, prior_yaw, "no coarse cell on the map")
        mu, cov, unobserved = self.fuse(wins, self.temperature)
        pts = np.concatenate([w.points[0].reshape(-1, 2) for w in wins])
        sc = np.concatenate([w.scores[0].ravel() for w in wins])
        ib = int(np.argmax(sc))
        best = float(sc[ib])
        second = self._second_mode(wins, pts[ib])
        # the paper's outlier test: rotated chips near the peak must not beat it. With a yaw estimate,
        # "rotated" means beyond the fine network's yaw plateau around the window's yaw
        plateau = math.radians(cfg.yaw_rescan_deg) if cfg.yaw_mode == "estimate" else 0.0
        near_rot = []
        for w in wins:
            rot = np.abs(wrap_angle(w.yaws - w.yaws[0])) > plateau + 1e-9
            if rot.any():
                near = np.hypot(*(w.points[rot] - pts[ib]).transpose(3, 0, 1, 2)) <= 2.0
                near_rot.append(float(w.scores[rot][near].max(initial=-np.inf)))
        rot_best = max(near_rot) if near_rot else -np.inf
        contrast = best - rot_best
        lam = np.linalg.eigvalsh(cov)  # ascending; the unobserved axes are the largest
        sigma_max = float(np.sqrt(lam[len(lam) - 1 - unobserved])) if unobserved < 2 else math.inf
        best_win = max(range(len(wins)), key=lambda k: float(wins[k].scores[0].max()))
        self.last_volume = wins[best_win].scores.astype(np.float32)
        self.last_window = wins[best_win]
        yaw, yaw_var = float(prior_yaw), None
        if cfg.yaw_mode == "estimate":
            yaw, yaw_var = self._yaw_measurement(wins[best_win])
            if not cfg.yaw_factor:
                yaw_var = None
        reason = "ok"
        if cfg.reject_edge_peak and self._edge_peak(wins, ib):
            reason = "edge: the peak lies on the border of the scanned window"
        elif best - second < cfg.min_peak_margin:
            reason = f"ambiguous: peak margin {best - second:.3f} < {cfg.min_peak_margin}"
        elif contrast < cfg.min_yaw_contrast:
            reason = f"rotated match: yaw contrast {contrast:.3f} < {cfg.min_yaw_contrast}"
        elif unobserved == 2:
            reason = "flat: the scores do not fall off across the window on any axis"
        elif sigma_max > cfg.max_sigma_m:
            reason = f"spread {sigma_max:.1f} m > {cfg.max_sigma_m} m"
        k = cfg.covariance_inflation
        return Registration(
            stamp=float(stamp), x=float(mu[0]), y=float(mu[1]), yaw=yaw, covariance=cov * k,
            yaw_variance=None if yaw_var is None else yaw_var * k,
            score=best, accepted=reason == "ok", reason=reason,
            extras={"search": how, "windows": len(wins), "second_peak": second, "yaw_contrast": contrast,
                    "peak_xy": pts[ib].tolist(), "sigma_max": sigma_max, "unobserved_axes": unobserved, "coverage": coverage,
                    "temperature": self.temperature},
        )

    @staticmethod
    def _edge_peak(wins: list[FineWindow], ib: int) -> bool:
        """Whether flat index ``ib`` (over the windows' unrotated lattices, in order) is on the
        border of its window."""
        for w in wins:
            n = w.scores[0].size
            if ib < n:
                iu, iv = np.unravel_index(ib, w.scores[0].shape)
                nu, nv = w.scores[0].shape
                return bool(iu in (0, nu - 1) or iv in (0, nv - 1)) and min(nu, nv) > 2
            ib -= n
        return False

    def _yaw_measurement(self, w: FineWindow) -> tuple[float, float]:
        """Heading (rad) and its variance (rad^2) from the scores of each scanned yaw near the
        window's peak (within 2 m): ``p ∝ exp(score / T)`` over the yaws, its mean and spread, plus
        ``yaw_sigma_floor_deg`` in quadrature."""
        iu, iv = np.unravel_index(int(np.argmax(w.scores[0])), w.scores[0].shape)
        near = np.hypot(*(w.points - w.points[0, iu, iv]).transpose(3, 0, 1, 2)) <= 2.0
        mean, var = self._yaw_softmax(w.yaws, np.where(near, w.scores, -np.inf).reshape(len(w.yaws), -1).max(axis=1))
        return float(wrap_angle(w.yaws[0] + mean)), var + math.radians(self.cfg.yaw_sigma_floor_deg) ** 2

    def _yaw_softmax(self, yaws: np.ndarray, s: np.ndarray) -> tuple[float, float]:
        """Mean offset from ``yaws[0]`` (rad) and variance (rad^2) of ``p ∝ exp(s / T)`` over the
        scanned yaws with a finite score. The fine network scores every yaw within about 8 deg of
        the truth alike and falls steeply beyond 10 deg, so this mean is the centre of the plateau."""
        ok = np.isfinite(s)
        d = wrap_angle(yaws[ok] - yaws[0])
        p = np.exp((s[ok] - s[ok].max()) / self.temperature)
        p /= p.sum()
        mean = float(p @ d)
        return mean, float(p @ (d - mean) ** 2)

    def _second_mode(self, wins: list[FineWindow], best_xy: np.ndarray) -> float:
        """The best local maximum of the unrotated volumes farther than ``mode_separation_m`` from
        ``best_xy`` and, in the best point's own window, separated from it by a ``mode_valley``
        deep valley (-1 when there is none)."""
        from scipy.ndimage import maximum_filter

        second = -1.0
        for w in wins:
            v = w.scores[0]
            d = np.hypot(*(w.points[0] - best_xy).transpose(2, 0, 1))
            peaks = (v >= maximum_filter(v, size=3, mode="constant", cval=-np.inf)) & np.isfinite(v)
            jb = np.unravel_index(int(np.argmin(d)), d.shape)
            own = d[jb] <= 1e-6 and self.cfg.mode_valley > 0  # the best point is in this window
            for iu, iv in zip(*np.nonzero(peaks & (d > self.cfg.mode_separation_m))):
                if float(v[iu, iv]) > second and (not own or self._valley(v, jb, (iu, iv))):
                    second = float(v[iu, iv])
        return second

    def _valley(self, v: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
        """Whether the scores ``v`` on the segment between lattice points ``a`` and ``b`` (nearest
        points) dip ``mode_valley`` below the lower end: two modes rather than one ridge."""
        n = 2 * max(abs(b[0] - a[0]), abs(b[1] - a[1])) + 1
        t = np.linspace(0.0, 1.0, n)
        su, sv = np.rint(a[0] + t * (b[0] - a[0])).astype(int), np.rint(a[1] + t * (b[1] - a[1])).astype(int)
        low = min(float(v[a]), float(v[b]))
        return bool(v[su, sv].min() <= low - self.cfg.mode_valley)
