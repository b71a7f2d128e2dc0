"""Classical mode: RGB local-map registration (the paper's baseline, after Litman et al.).

No learned model. The coloured BEV of the last few RGB-D frames (the same lifting as the learned
path, with RGB as the features) is matched against the aerial RGB crop around the current
estimate by masked normalised cross-correlation over (x, y, yaw) with the Rust scanner; the volume
gives a position, a heading, a covariance and the outlier tests.

Frames: the BEV is in the robot body frame (FLU, BEV layout of ``rust/src/lib.rs``); the aerial
target is cut map-aligned (yaw 0: axis 0 east, axis 1 north) at the BEV's cell size, so a template
rotated by the robot's world yaw lines up with it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from .. import geometry
from ..errors import ConfigError
from ..grid import GridSpec
from ..maps import AerialMap
from ..maps.tiling import extract_chips
from ..types import Estimate, Registration, RegistrationDiagnostics, ScanVolume, wrap_angle
from .base import StackBuffer
from .volume import DenseScanConfig, dense_scan, offset_centres, volume_stats

__all__ = ["ClassicalConfig", "LocalBev", "ClassicalMatcher"]


@dataclass(frozen=True)
class ClassicalConfig:
    """Settings of the classical registration."""

    grid: GridSpec = field(default_factory=GridSpec)  #: lifting grid (0.3 m cells, robot centred)
    window_frames: int = 10  #: frames accumulated into the local coloured BEV (1 s at 10 Hz)
    stride: int = 2  #: lifting stride on the image (speed; 2 = every other pixel)
    min_depth: float = 2.5  #: m, stereo near limit
    max_depth: float = 25.0  #: m; farther returns are too sparse on the ground to match
    search_radius_m: float = 16.0  #: largest x, y search [-r, r] around the estimate (paper: G/2)
    yaw_range_deg: float = 20.0  #: largest yaw search [-range, range] around the estimate (paper)
    #: the localizer narrows the search to 3 sigma of the estimate's covariance plus these margins,
    #: never below the minima (a confident track costs a small scan; a lost one the full window)
    search_margin_m: float = 2.0
    min_search_radius_m: float = 4.0
    yaw_margin_deg: float = 3.0
    min_yaw_range_deg: float = 6.0
    yaw_step_deg: float = 2.5  #: yaw step
    min_coverage: float = 0.15  #: share of BEV cells with data needed to try a registration
    min_overlap: float = 0.5  #: offsets overlapping less of the template's data score -inf
    temperature: float = 0.02  #: softmax temperature on NCC scores (see the calibration note)
    min_peak_ncc: float = 0.15  #: the best NCC must reach this
    min_peak_margin: float = 0.03  #: best NCC minus the best NCC more than 2 m away
    max_sigma_m: float = 6.0  #: reject when the covariance's largest std-dev exceeds this
    covariance_floor_m: float = 0.5  #: std-dev added in quadrature (cell size, residual bias)
    #: the position covariance of the softmax volume is multiplied by this before the floor. The
    #: softmax at ``temperature`` gives a sharp mean but a covariance too narrow for real imagery;
    #: a higher temperature widens it but also blurs the mean. The spread test (``max_sigma_m``)
    #: reads the unscaled covariance, so this changes no accept/reject decision of the matcher.
    covariance_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.window_frames < 1 or self.stride < 1:
            raise ConfigError(f"ClassicalConfig: window_frames and stride must be >= 1, got {self.window_frames}, {self.stride}")
        if not (self.search_radius_m > 0 and self.yaw_step_deg > 0 and self.temperature > 0 and self.covariance_scale > 0):
            raise ConfigError("ClassicalConfig: search_radius_m, yaw_step_deg, temperature and covariance_scale must be > 0")
        if not (0 < self.min_search_radius_m <= self.search_radius_m and 0 <= self.min_yaw_range_deg <= self.yaw_range_deg):
            raise ConfigError("ClassicalConfig: need 0 < min_search_radius_m <= search_radius_m and min_yaw_range_deg <= yaw_range_deg")


class LocalBev:
    """The coloured BEV of the last ``window`` frames, warped into the newest frame.

    Each frame is lifted with features (r, g, b, 1): after the per-voxel mean and pillar max the 4th
    channel is 1 exactly where the pillar has data, so warping it with the colours and dividing gives
    the occupancy-weighted mean colour of the window.
    """

    def __init__(self, cfg: ClassicalConfig, min_frames: int = 1) -> None:
        self.cfg = cfg
        self.min_frames = int(min_frames)  #: frames needed before ``ready()`` (the localizer's ``min_window_frames``)
        self._frames: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=cfg.window_frames)
        self._stack = StackBuffer()  # the window's BEVs, stacked at every render
        self._warped = StackBuffer()  # and warped into the newest frame

    def add(self, frame, odom: np.ndarray) -> None:
        """Add a ``bevloc.io.Frame`` at odometry pose ``odom`` (3,) (``GroundWindow``)."""
        self.add_images(frame.rgb, frame.depth, frame.K, frame.T_base_cam, odom)

    def ready(self) -> bool:
        """Whether at least ``min_frames`` frames are in the window."""
        return len(self._frames) >= self.min_frames

    def add_images(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray, odom: np.ndarray) -> None:
        """rgb (H, W, 3) uint8, depth (H, W) float32 m, K (3, 3), T_base_cam (4, 4), odom (3,)."""
        s = self.cfg.stride
        h, w = depth.shape
        # the sampled pixels channel-major as uint8 first: numpy's cast of a contiguous array is
        # twice as fast as of the strided view (0.08 against 0.17 ms at 512 x 384, stride 2)
        small = np.ascontiguousarray(rgb[s // 2 : (h // s) * s : s, s // 2 : (w // s) * s : s].transpose(2, 0, 1))
        # (r, g, b, 1), the same float32 values as ``astype(np.float32) / 255``
        feats = np.empty((4, *small.shape[1:]), np.float32)
        np.divide(small, np.float32(255.0), out=feats[:3])
        feats[3] = 1.0
        bev, _ = geometry.lift_bev(
            feats, depth.astype(np.float32, copy=False), K, T_base_cam, self.cfg.grid,
            stride=s, min_depth=self.cfg.min_depth, max_depth=self.cfg.max_depth,
        )
        self._frames.append((bev, np.asarray(odom, dtype=np.float64)))

    def __len__(self) -> int:
        return len(self._frames)

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """(colour (3, nx, ny) float32 in [0, 1], weight (nx, ny) float32 in [0, 1])."""
        bevs = self._stack.stack([b for b, _ in self._frames])
        poses = np.stack([p for _, p in self._frames])
        b, c, nx, ny = bevs.shape
        out = self._warped.array((b * c, nx, ny), np.float32)
        stack = geometry.temporal_stack(bevs, poses, self.cfg.grid, out=out).reshape(b, c, nx, ny)
        wsum = stack[:, 3].sum(axis=0)
        colour = stack[:, :3].sum(axis=0) / np.maximum(wsum, 1e-6)
        return colour.astype(np.float32), np.clip(wsum, 0.0, 1.0).astype(np.float32)


class ClassicalMatcher:
    """Registers the local coloured BEV against an aerial map around a prior pose (a ``Matcher``)."""

    score_name = "ncc"  #: what the volume's scores are (named in the rejection reasons)

    def __init__(self, aerial_map: AerialMap, cfg: ClassicalConfig | None = None) -> None:
        self.map = aerial_map
        self.cfg = cfg or ClassicalConfig()
        nx, ny, _ = self.cfg.grid.shape
        if nx != ny:
            raise ConfigError(f"ClassicalConfig.grid: the scanner needs a square BEV, got {nx} x {ny}")
        self.cell = float(self.cfg.grid.voxel_size[0])
        self.scan_cfg = DenseScanConfig(normalize="ncc", min_overlap=self.cfg.min_overlap)
        self.temperature = self.cfg.temperature  #: of the volume's softmax

    def cache_stats(self) -> dict[str, int]:
        """No cache: ``{"hits": 0, "misses": 0}`` (``Matcher``)."""
        return {"hits": 0, "misses": 0}

    def register(self, window: LocalBev, prior: Estimate) -> Registration:
        """Match the window's BEV around ``prior`` (``Matcher``): refused when the estimate lies
        outside the map, else scanned over the ``search_window`` of the prior's covariance."""
        xy = np.array([prior.x, prior.y])
        if not self.map.contains(xy[None])[0]:
            return Registration.rejected(prior.stamp, xy, prior.yaw, "estimate outside the map")
        t0 = time.perf_counter()
        colour, weight = window.render()
        radius, yaw_range = self.search_window(prior.covariance[:2, :2], float(prior.covariance[2, 2]))
        t = time.perf_counter()
        reg = self.scan(prior.stamp, colour, weight, xy, prior.yaw, radius, yaw_range)
        seconds = {"bev_render": t - t0, "register": time.perf_counter() - t}
        return replace(reg, diagnostics=replace(reg.diagnostics, seconds=seconds))

    def search_window(self, position_cov: np.ndarray | None, yaw_var: float | None) -> tuple[float, float]:
        """(radius m, yaw range deg) for a prior with this covariance: 3 sigma plus the margins,
        clipped to [minimum, configured maximum]; None = the full window."""
        cfg = self.cfg
        r, a = cfg.search_radius_m, cfg.yaw_range_deg
        if position_cov is not None and np.all(np.isfinite(position_cov)):
            sigma = math.sqrt(max(float(np.linalg.eigvalsh(np.asarray(position_cov)[:2, :2]).max()), 0.0))
            r = min(cfg.search_radius_m, max(cfg.min_search_radius_m, 3.0 * sigma + cfg.search_margin_m))
        if yaw_var is not None and math.isfinite(yaw_var):
            a = min(cfg.yaw_range_deg, max(cfg.min_yaw_range_deg, 3.0 * math.degrees(math.sqrt(max(yaw_var, 0.0))) + cfg.yaw_margin_deg))
        return r, a

    def scan(
        self, stamp: float, colour: np.ndarray, weight: np.ndarray, prior_xy: np.ndarray, prior_yaw: float,
        search_radius_m: float | None = None, yaw_range_deg: float | None = None,
    ) -> Registration:
        """Match a BEV (colour (3, nx, ny), weight (nx, ny)) around the prior (world m, rad),
        over x, y in [-r, r] and yaw in [-a, a] deg (default: the configured maxima)."""
        cfg = self.cfg
        radius = cfg.search_radius_m if search_radius_m is None else float(search_radius_m)
        yaw_range = cfg.yaw_range_deg if yaw_range_deg is None else float(yaw_range_deg)
        target_px = self.cfg.grid.shape[0] + 2 * int(math.ceil(radius / self.cell))
        n_yaw = 2 * int(math.ceil(yaw_range / cfg.yaw_step_deg)) + 1
        yaw_offsets = np.deg2rad(np.linspace(-yaw_range, yaw_range, n_yaw))
        coverage = float((weight > 0.5).mean())
        if coverage < cfg.min_coverage:
            return Registration.rejected(stamp, prior_xy, prior_yaw, f"coverage {coverage:.2f} < {cfg.min_coverage}")
        prior_xy = np.asarray(prior_xy, dtype=np.float64).reshape(2)
        chips = extract_chips(self.map, prior_xy[None], [0.0], target_px, chip_resolution=self.cell)
        target = np.ascontiguousarray(chips.images[0][..., :3].transpose(2, 0, 1) / 255.0, dtype=np.float32)
        target_mask = chips.valid[0].astype(np.float32)
        yaws = wrap_angle(prior_yaw + yaw_offsets)
        scores = self.score(colour, weight, target, target_mask, np.asarray(yaws))
        diag = RegistrationDiagnostics(scan=ScanVolume(scores, "map", prior_xy, np.asarray(yaws, dtype=np.float64), self.cell, bev=(colour, weight)))
        if not np.isfinite(scores).any():
            return Registration.rejected(stamp, prior_xy, prior_yaw, "no offset overlaps the map enough", diag)
        cu, cv = offset_centres(target.shape, colour.shape)
        # target index a -> world offset (a + 0.5 - S/2) * cell from the chip centre (yaw-0 layout)
        xs = prior_xy[0] + (cu + 0.5 - target_px / 2) * self.cell
        ys = prior_xy[1] + (cv + 0.5 - target_px / 2) * self.cell
        st = volume_stats(scores, xs, ys, np.asarray(yaws, dtype=np.float64), self.temperature, top_k=8,
                          nms_radius=max(1, int(round(2.0 / self.cell))))
        return self.verdict(stamp, st, coverage, radius, yaw_range, diag)

    def score(self, colour: np.ndarray, weight: np.ndarray, target: np.ndarray, target_mask: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        """The (R, U, V) volume of the BEV against the aerial crop (``scan``): masked NCC of the colours."""
        return dense_scan(colour, weight, target, target_mask, yaws, self.scan_cfg)

    def verdict(self, stamp: float, st, coverage: float, radius: float, yaw_range: float,
                diag: RegistrationDiagnostics) -> Registration:
        """The registration of a scanned volume's statistics ``st`` (``volume_stats``): the softmax
        mean and covariance (scaled, plus the floor) and the outlier tests on the peaks and spread."""
        cfg = self.cfg
        best = float(st.peak_score[0])
        second = float(st.peak_score[1]) if len(st.peak_score) > 1 else -1.0
        floor = np.eye(2) * cfg.covariance_floor_m**2
        sigma_max = float(np.sqrt(np.linalg.eigvalsh(st.cov + floor).max()))
        cov = cfg.covariance_scale * st.cov + floor
        reason = "ok"
        if best < cfg.min_peak_ncc:
            reason = f"peak {self.score_name} {best:.3f} < {cfg.min_peak_ncc}"
        elif best - second < cfg.min_peak_margin:
            reason = f"ambiguous: peak margin {best - second:.3f} < {cfg.min_peak_margin}"
        elif sigma_max > cfg.max_sigma_m:
            reason = f"spread {sigma_max:.1f} m > {cfg.max_sigma_m} m"
        return Registration(
            stamp=float(stamp), x=float(st.mean[0]), y=float(st.mean[1]), yaw=float(st.yaw_mean),
            covariance=cov, yaw_variance=float(st.yaw_var) + math.radians(cfg.yaw_step_deg) ** 2 / 12,
            score=best, accepted=reason == "ok", reason=reason,
            extras={"coverage": coverage, "second_peak": second, "peak_xyyaw": st.peak_xyyaw[0].tolist(), "sigma_max": sigma_max,
                    "search_radius_m": radius, "yaw_range_deg": yaw_range},
            diagnostics=diag,
        )
