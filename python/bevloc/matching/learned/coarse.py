"""Step 1 of the learned matching, the coarse search (AeroBEV): ``CoarseSearch``.

The map-aligned crop of ``cells_per_axis`` x ``cells_per_axis`` cells around the *current
estimate* (never the ground truth) is encoded cell by cell into ``E_AC``; the ``top_k`` cells by
``E_AC . E_G`` are the coarse matches, weighted with the paper's rule (the best three carry 70 %;
``bevloc.matching.volume.paper_weights``), and each is refined by a fine window (``fine``).

Tracking (beyond the paper, on by default): when the estimate is confident (largest position
std-dev at most ``track_sigma_m``) the coarse step is skipped and one window is scanned around the
estimate, with a radius of 3 sigma plus a margin, clipped to [``min_track_radius_m``,
``max_track_radius_m``] (as the classical mode); a lost track uses the full coarse-to-fine search.
``coarse="always"`` runs the paper's search at every registration (``LearnedMatcher.windows``).
"""

from __future__ import annotations

import numpy as np

from ...backends import EmbeddingBackend
from ...maps import AerialMap
from ...maps.chips import to_chw
from ...maps.tiling import extract_cells
from .config import LearnedConfig
from .ground import as_numpy

__all__ = ["CoarseSearch"]


class CoarseSearch:
    """Scores the cells of the crop around a position by ``E_AC . E_G``."""

    def __init__(self, aerial_map: AerialMap, backend: EmbeddingBackend, cfg: LearnedConfig) -> None:
        self.map = aerial_map
        self.backend = backend
        self.cfg = cfg
        g = backend.cfg.ground.grid
        self.cell_m = max(g.shape[0] * g.voxel_size[0], g.shape[1] * g.voxel_size[1])  #: a cell's side = the ground BEV's, m
        self.cell_px = max(1, round(self.cell_m / aerial_map.resolution))
        self.scale = 1.0 / 255.0 if aerial_map.dtype == np.uint8 else 1.0

    def scores(self, e_g: np.ndarray, prior_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres (M, 2) m and scores (M,) ``E_AC . E_G`` of the crop around ``prior_xy``;
        cells mostly off the map score -inf."""
        n = self.cfg.cells_per_axis
        cells = extract_cells(self.map, prior_xy, n * self.cell_px, self.cell_px)
        x = to_chw(cells.images, self.scale)
        scores = (self.backend.encode_coarse(x) @ as_numpy(e_g)).astype(np.float64)
        scores[cells.valid.reshape(len(scores), -1).mean(axis=1) < 0.5] = -np.inf
        return cells.centers, scores
