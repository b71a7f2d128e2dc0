"""``LearnedConfig``: the settings of the learned coarse-to-fine registration, and the one rule
that resolves its softmax temperature (``learned_temperature``).

Where a field's comment says "module doc", the method it refers to is documented in
``bevloc.matching.learned`` and the module of its step (``coarse``, ``fine``, ``assess``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ...errors import ConfigError

__all__ = ["DEFAULT_TEMPERATURE", "LearnedConfig", "learned_temperature"]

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
    #: rotated volumes at +-this, deg (paper: [-20, 20]); with yaw_mode="estimate" it bounds the
    #: heading correction one registration can measure (measurements: docs/experiments.md)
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
    #: yaw factor when ``FusionConfig.use_registration_yaw``), which corrects a drifting odometry
    #: heading. False: the measurement only picks the yaw of the position volume (the rescan)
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
    #: lower of the two, so ripples along one broad ridge (a trail) are not two modes; 0 counts
    #: every far maximum
    mode_valley: float = 0.1
    max_sigma_m: float = 6.0  #: reject when the covariance's largest std-dev exceeds this, m
    #: an axis of the volume's covariance is *unobserved* when its variance is at least this share
    #: of a uniform distribution's over the scanned extent along it (``r^2 / 3`` for half-extent
    #: ``r``): the scores do not fall off inside the window (a trail scores alike along its
    #: length), so the softmax mean on that axis is only the window's centre, i.e. the prior.
    #: Such an axis gets ``ridge_sigma_m`` (the registration constrains the other axis only,
    #: like a degenerate scan match); both axes unobserved rejects. 0 = off
    ridge_ratio: float = 0.5
    ridge_sigma_m: float = 50.0  #: std-dev given to an unobserved axis, m
    #: reject when the best score lies on the border of its window's lattice: the scores still rise
    #: beyond the scanned area (typically a ridge along a trail), so the window may not contain the
    #: match
    reject_edge_peak: bool = False
    covariance_floor_m: float = 0.75  #: std-dev added in quadrature (lattice step, residual bias)
    #: extra std-dev along the robot's forward axis, in quadrature: the ground BEV is a forward
    #: wedge, so the fine scores change less along-track than across it and the peak's along-track
    #: error is the larger one (``tools/val_registration_errors.py`` measures both on the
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


def learned_temperature(cfg: LearnedConfig, calibrated: float | None = None) -> float:
    """The softmax temperature the learned matcher runs at: ``cfg.temperature`` when set, else the
    checkpoint's calibrated one (``calibrated``, ``bevloc.train.calibrate``), else
    ``DEFAULT_TEMPERATURE``. (``bevloc.localize.resolve_config`` writes it into the config.)"""
    return float(cfg.temperature or calibrated or DEFAULT_TEMPERATURE)
