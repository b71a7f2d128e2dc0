"""Coarse recall@k on a world's test trajectories, for learned checkpoints and the classical baseline.

Queries: at most ``EvalConfig.max_queries`` windows of the model's length, spread evenly over the
world's test trajectories (``train.validate.query_indices``). For each, the map-aligned crop of
``cells_per_axis`` x ``cells_per_axis`` cells of side ``S_cell`` (the ground BEV's footprint, as in
training) is cut *around the ground truth*, as the paper defines the metric; cells mostly off the
map (valid share < 1/2) are no candidates. Containment rule (``metrics.coarse_hits``): a cell
contains the ground truth when ``|dx| < S_cell/2`` and ``|dy| < S_cell/2`` from its centre; a
query with no containing candidate is counted as ``uncovered``, never as a hit.

* Learned: a cell's score is ``E_AC . E_G`` (``train.validate.evaluate_queries``).
* Classical (the RGB local-map registration baseline): the window's coloured BEV (``LocalBev``, the
  same frames) is scanned by masked NCC (``dense_scan``) at the ground-truth heading over every
  offset of the crop at the BEV's cell size (0.3 m); a cell's score is the best NCC over the
  offsets whose robot position lies inside the cell (the same half-open containment rule). This
  search inside the cell is what a registration does. As the crop is centred on the ground
  truth, the true cell's centre *is* the ground truth, so the search mostly gives the wrong cells
  more chances; the score at the cell centre alone is reported too (``classical (cell centre)``). A window whose BEV overlaps
  nothing scores -inf everywhere and counts as a miss at every k.
* Dense (``dense_recall``): the same, with the dense mode's networks on its 0.6 m grid
  (``matching.dense``): a cell's score is the best feature dot product inside it.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..data import BagMapDataset, SampleConfig
from ..maps import load_map
from ..maps.tiling import extract_chips
from ..matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from ..matching.volume import offset_centres
from ..train.run import RunConfig
from ..train.samples import TrainSamples
from ..train.validate import ValidationConfig, evaluate_queries, query_indices
from ..trajectory import fine_rmse
from .config import EvalConfig
from .data import EvalWorld
from .metrics import RecallResult, coarse_hits, in_cell, recall_at_k

__all__ = ["sample_config", "learned_recall", "classical_recall", "dense_recall", "classical_cell_scores"]


def sample_config(model_cfg, resolution: float, cells_per_axis: int) -> SampleConfig:
    """The windows and cells of ``model_cfg`` on a map of ``resolution`` m/px (training's geometry)."""
    return RunConfig(model=model_cfg, cells_per_axis=cells_per_axis).sample_config(resolution)


def _dataset(world: EvalWorld, cache_dir: Path, scfg: SampleConfig) -> BagMapDataset:
    return BagMapDataset([(t.bag, t.gt) for t in world.trajectories], world.map_tif, cache_dir / world.name, scfg)


def learned_recall(model, world: EvalWorld, cfg: EvalConfig, cache_dir: Path) -> tuple[RecallResult, float]:
    """(recall@1..k_max, the fine chip error at the true heading in m: ``validate``'s fine RMSE)."""
    ds = _dataset(world, cache_dir, sample_config(model.cfg, world.resolution, cfg.cells_per_axis))
    hits, est, gts = evaluate_queries(model, TrainSamples(ds, model.cfg), ValidationConfig(max_queries=cfg.max_queries))
    hits = [None if h is None else _extend(h, cfg.k_max) for h in hits]
    return recall_at_k(hits, cfg.k_max), fine_rmse(est, gts)


def _extend(h: np.ndarray, k_max: int) -> np.ndarray:
    """Hits of k = 1..10 extended/truncated to 1..k_max (a hit at k stays a hit at larger k)."""
    if len(h) >= k_max:
        return h[:k_max]
    return np.concatenate([h, np.full(k_max - len(h), bool(h[-1]) if len(h) else False)])


def classical_cell_scores(matcher, colour: np.ndarray, weight: np.ndarray, gt_xy: np.ndarray, gt_yaw: float,
                          centers: np.ndarray, cell_size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per cell [M] the registration score of the BEV (colour (3, n, n), weight (n, n)) at heading
    ``gt_yaw`` (``matcher.score``: the masked NCC of a ``ClassicalMatcher``, the feature dot product
    of a ``DenseMatcher``): (the best over the offsets inside the cell, the one at the offset
    nearest the cell centre); cells: centres [M x 2] m, side ``cell_size_m``; -inf where nothing
    overlaps enough."""
    res = matcher.cell
    reach = np.abs(np.asarray(centers) - np.asarray(gt_xy)[None]).max() + cell_size_m / 2 if len(centers) else 0.0
    target_px = colour.shape[1] + 2 * int(math.ceil(reach / res)) + 1
    chips = extract_chips(matcher.map, np.asarray(gt_xy, dtype=np.float64)[None], [0.0], target_px, chip_resolution=res)
    target = np.ascontiguousarray(chips.images[0][..., :3].transpose(2, 0, 1) / 255.0, dtype=np.float32)
    mask = chips.valid[0].astype(np.float32)
    vol = matcher.score(colour, weight, target, mask, np.array([gt_yaw], dtype=np.float64))[0]
    cu, cv = offset_centres(target.shape, colour.shape)
    xs = gt_xy[0] + (cu + 0.5 - target_px / 2) * res
    ys = gt_xy[1] + (cv + 0.5 - target_px / 2) * res
    out = np.full(len(centers), -np.inf)
    c = np.asarray(centers, dtype=np.float64)
    in_u = in_cell(np.column_stack([xs, np.zeros_like(xs)]), np.column_stack([c[:, 0], np.zeros(len(c))]), cell_size_m)
    in_v = in_cell(np.column_stack([np.zeros_like(ys), ys]), np.column_stack([np.zeros(len(c)), c[:, 1]]), cell_size_m)
    for m in range(len(c)):
        block = vol[np.ix_(in_u[:, m], in_v[:, m])]
        if block.size and np.isfinite(block).any():
            out[m] = float(block[np.isfinite(block)].max())
    centre = vol[np.abs(xs[:, None] - c[None, :, 0]).argmin(axis=0), np.abs(ys[:, None] - c[None, :, 1]).argmin(axis=0)]
    return out, centre.astype(np.float64)


def classical_recall(world: EvalWorld, cfg: EvalConfig, cache_dir: Path, model_cfg) -> dict[str, RecallResult]:
    """Recall@1..k_max of the classical baseline on the windows and cells of ``model_cfg``:
    ``{"classical": best offset inside each cell, "classical (cell centre)": the NCC at the centre}``."""
    return _registration_recall("classical", lambda m, window: ClassicalMatcher(m, replace(ClassicalConfig(), window_frames=window)),
                                world, cfg, cache_dir, model_cfg)


def dense_recall(net, world: EvalWorld, cfg: EvalConfig, cache_dir: Path, model_cfg) -> dict[str, RecallResult]:
    """Recall@1..k_max of the dense mode's networks (``net``: a ``DenseMatcherNet`` or an
    ``OnnxDenseNet``) used as a coarse localizer, scored as the classical baseline is on the same
    windows and cells of ``model_cfg``, on the dense grid: ``{"dense": ..., "dense (cell centre)": ...}``."""
    from ..matching.dense import DenseConfig, DenseMatcher

    return _registration_recall("dense", lambda m, window: DenseMatcher(m, net, DenseConfig(window_frames=window)),
                                world, cfg, cache_dir, model_cfg)


def _registration_recall(name: str, make_matcher, world: EvalWorld, cfg: EvalConfig, cache_dir: Path,
                         model_cfg) -> dict[str, RecallResult]:
    """Recall of a registration matcher (``make_matcher(aerial_map, window_frames)``) over the
    crops of ``model_cfg``'s queries: the best score inside each cell and the score at its centre."""
    ds = _dataset(world, cache_dir, sample_config(model_cfg, world.resolution, cfg.cells_per_axis))
    matcher = make_matcher(load_map(world.map_tif), ds.config.window)
    cell_m = ds.config.cell_size * world.resolution
    hits: dict[str, list[np.ndarray | None]] = {name: [], f"{name} (cell centre)": []}
    for k in query_indices(len(ds), cfg.max_queries):
        s = ds[int(k)]
        bev = LocalBev(matcher.cfg)
        T = s["T_base_cam"].numpy()
        for i in range(len(s["rgb"])):
            bev.add_images(s["rgb"][i].numpy(), s["depth"][i].numpy(), s["K"][i].numpy(), T, s["odom"][i].numpy())
        colour, weight = bev.render()
        gt = s["gt"][-1].numpy()
        centers = s["cell_centers"].numpy()
        on_map = s["cells_valid"].numpy().reshape(len(centers), -1).mean(axis=1) >= 0.5
        for key, scores in zip(hits, classical_cell_scores(matcher, colour, weight, gt[:2], float(gt[2]), centers, cell_m)):
            scores[~on_map] = -np.inf
            h = coarse_hits(scores, centers, cell_m, gt[:2], cfg.k_max)
            if h is not None and not np.isfinite(scores).any():
                h = np.zeros(cfg.k_max, dtype=bool)  # nothing scored: a miss, not a lucky tie order
            hits[key].append(h)
    return {key: recall_at_k(h, cfg.k_max) for key, h in hits.items()}
