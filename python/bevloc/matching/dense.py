"""Dense mode (beyond the paper): the classical mode's coloured BEV window and search, with learned
features on both sides and a likelihood trained to be calibrated (``bevloc.models.dense``).

Per registration: the window's coloured BEV (``LocalBev`` on the dense grid, 0.6 m cells) goes
through the ground network, the map-aligned aerial crop around the estimate (at the same cell
size) through the aerial network, and the Rust ``dense_scan`` (``normalize="dot"``, FFT)
correlates the two over every offset in the search radius and every yaw. The volume's
``softmax(score / T)`` at the network's learned temperature gives the position, heading and
covariance; the outlier tests are the classical ones (``ClassicalMatcher.verdict``) on the dot
scores. Frames as in ``bevloc.matching.classical``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..grid import GridSpec
from ..maps import AerialMap
from ..maps.tiling import extract_chips
from ..types import Registration, RegistrationDiagnostics, ScanVolume, wrap_angle
from .classical import ClassicalConfig, ClassicalMatcher
from .volume import DenseScanConfig, dense_scan, offset_centres, volume_stats

__all__ = ["DenseConfig", "DenseMatcher", "DENSE_GRID"]

#: the dense mode's BEV grid: 0.6 m cells over the paper's 32 m (53 x 53 pillars, robot centred)
DENSE_GRID = GridSpec(voxel_size=(0.6, 0.6, 3.0), shape=(53, 53, 5))


@dataclass(frozen=True)
class DenseConfig(ClassicalConfig):
    """Settings of the dense registration: ``ClassicalConfig``'s, on ``DENSE_GRID``, with the
    thresholds read on the dot scores; ``temperature`` None = the network's learned one."""

    grid: GridSpec = field(default_factory=lambda: DENSE_GRID)
    temperature: float | None = None  # type: ignore[assignment]
    min_peak_ncc: float = 0.0  #: the best dot score must reach this
    min_peak_margin: float = 0.0  #: best score minus the best more than 2 m away

    def __post_init__(self) -> None:
        if self.temperature is not None and not self.temperature > 0:
            raise ConfigError(f"DenseConfig.temperature: must be > 0 or None, got {self.temperature}")
        import dataclasses

        ClassicalConfig.__post_init__(dataclasses.replace(self, temperature=1.0) if self.temperature is None else self)


class DenseMatcher(ClassicalMatcher):
    """Registers the dense mode's window (``LocalBev`` on ``cfg.grid``) against the map with a
    ``DenseMatcherNet`` (torch) or an ``OnnxDenseNet`` (``bevloc.backends.dense_onnx``) (a ``Matcher``)."""

    score_name = "dot"

    def __init__(self, aerial_map: AerialMap, net, cfg: DenseConfig | None = None) -> None:
        super().__init__(aerial_map, cfg or DenseConfig())
        self.net = net.eval()
        self.temperature = float(self.cfg.temperature or net.temperature)
        self.scan_cfg = DenseScanConfig(normalize="dot", min_overlap=net.cfg.min_overlap)

    def scan(
        self, stamp: float, colour: np.ndarray, weight: np.ndarray, prior_xy: np.ndarray, prior_yaw: float,
        search_radius_m: float | None = None, yaw_range_deg: float | None = None,
    ) -> Registration:
        """As ``ClassicalMatcher.scan``, on the learned features and the dot scores."""
        cfg = self.cfg
        radius = cfg.search_radius_m if search_radius_m is None else float(search_radius_m)
        yaw_range = cfg.yaw_range_deg if yaw_range_deg is None else float(yaw_range_deg)
        target_px = cfg.grid.shape[0] + 2 * int(math.ceil(radius / self.cell))
        n_yaw = 2 * int(math.ceil(yaw_range / cfg.yaw_step_deg)) + 1
        yaws = wrap_angle(prior_yaw + np.deg2rad(np.linspace(-yaw_range, yaw_range, n_yaw)))
        coverage = float((weight > 0.5).mean())
        if coverage < cfg.min_coverage:
            return Registration.rejected(stamp, prior_xy, prior_yaw, f"coverage {coverage:.2f} < {cfg.min_coverage}")
        prior_xy = np.asarray(prior_xy, dtype=np.float64).reshape(2)
        chips = extract_chips(self.map, prior_xy[None], [0.0], target_px, chip_resolution=self.cell)
        target = np.ascontiguousarray(chips.images[0][..., :3].transpose(2, 0, 1) / 255.0, dtype=np.float32)
        target_mask = chips.valid[0].astype(np.float32)
        t, a, x = self.net.features(colour, weight, target, target_mask)
        scores = dense_scan(t, a, x, target_mask, np.asarray(yaws), self.scan_cfg)
        diag = RegistrationDiagnostics(scan=ScanVolume(scores, "map", prior_xy, np.asarray(yaws, dtype=np.float64), self.cell, bev=(colour, weight)))
        if not np.isfinite(scores).any():
            return Registration.rejected(stamp, prior_xy, prior_yaw, "no offset overlaps the map enough", diag)
        cu, cv = offset_centres(target.shape, colour.shape)
        xs = prior_xy[0] + (cu + 0.5 - target_px / 2) * self.cell
        ys = prior_xy[1] + (cv + 0.5 - target_px / 2) * self.cell
        st = volume_stats(scores, xs, ys, np.asarray(yaws, dtype=np.float64), self.temperature, top_k=8,
                          nms_radius=max(1, int(round(2.0 / self.cell))))
        return self.verdict(stamp, st, coverage, radius, yaw_range, diag)
