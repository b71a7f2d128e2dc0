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

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..grid import GridSpec
from ..maps import AerialMap
from .classical import ClassicalConfig, ClassicalMatcher
from .volume import DenseScanConfig, dense_scan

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

    def score(self, colour: np.ndarray, weight: np.ndarray, target: np.ndarray, target_mask: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        """The (R, U, V) volume (``ClassicalMatcher.scan`` calls it): the masked mean dot product
        of the networks' features."""
        t, a, x = self.net.features(colour, weight, target, target_mask)
        return dense_scan(t, a, x, target_mask, yaws, self.scan_cfg)
