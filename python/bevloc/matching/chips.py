"""The fine-chip geometry of a model: ``chip_geometry(model_cfg)`` (it needs the ``ModelConfig``,
so it lives here, above the models layer). The geometry itself and the cutting are
``bevloc.maps.chips`` (see its docstring for how a chip's footprint follows the ground BEV);
``ChipGeometry``, ``cut_chips`` and ``to_chw`` are re-exported for the callers that import them
from here.
"""

from __future__ import annotations

from ..maps.chips import ChipGeometry, cut_chips, to_chw
from ..models.config import ModelConfig

__all__ = ["ChipGeometry", "chip_geometry", "cut_chips", "to_chw"]


def chip_geometry(model_cfg: ModelConfig) -> ChipGeometry:
    """The fine-chip geometry matching the ground BEV footprint of ``model_cfg``
    (``bevloc.maps.chips``): the grid's larger x-y extent over ``fine.chip_px`` pixels, centred
    on the grid's centre in the body frame."""
    g = model_cfg.ground.grid
    extent = max(g.shape[0] * g.voxel_size[0], g.shape[1] * g.voxel_size[1])
    cx = g.origin[0] + 0.5 * g.shape[0] * g.voxel_size[0]
    cy = g.origin[1] + 0.5 * g.shape[1] * g.voxel_size[1]
    px = model_cfg.fine.chip_px
    return ChipGeometry(size_px=px, resolution=extent / px, center_body=(cx, cy))
