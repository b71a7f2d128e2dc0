"""Train / validation / test trajectories with little spatial overlap (the paper: < 5 %).

The world is cut into zones and each split drives only on the trail edges whose midpoint lies in
its zone: test = the eastern 30 %, validation = the southern 22 % of the rest, train = the rest.
Routes start in the largest connected part of their zone's network. Overlap is measured as the
fraction of test poses with a train pose within ``overlap_radius`` metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import ConfigError
from .config import SynthConfig
from .trails import TrailNetwork
from .trajectory import Trajectory, drive, plan_route

__all__ = ["PlannedTrajectory", "zone_edges", "plan_trajectories", "overlap_fraction"]

TEST_EAST = 0.70  #: test zone: x > 0.70 * size
VAL_SOUTH = 0.22  #: validation zone: y < 0.22 * size (west of the test zone)


@dataclass(frozen=True)
class PlannedTrajectory:
    name: str  #: file stem, e.g. "train_03"
    split: str  #: "train", "val" or "test"
    traj: Trajectory


def zone_edges(net: TrailNetwork, size: float) -> dict[str, np.ndarray]:
    """(E,) bool masks of the edges each split may drive on."""
    mid = np.array([p[len(p) // 2] for p in net.polylines])
    test = mid[:, 0] > TEST_EAST * size
    val = ~test & (mid[:, 1] < VAL_SOUTH * size)
    return {"test": test, "val": val, "train": ~test & ~val}


def _largest_component_node(net: TrailNetwork, allowed: np.ndarray, rng: np.random.Generator) -> int:
    e = net.edges[allowed]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(net.nodes),) * 2)
    _, lab = connected_components(g, directed=False)
    used = np.unique(e)
    comp = np.bincount(lab[used]).argmax()
    return int(rng.choice(used[lab[used] == comp]))


def overlap_fraction(test_xy: np.ndarray, train_xy: np.ndarray, radius: float) -> float:
    """Fraction of the (N, 2) test positions with a (M, 2) train position within ``radius``."""
    if len(test_xy) == 0 or len(train_xy) == 0:
        return 0.0
    d, _ = cKDTree(train_xy).query(test_xy, k=1)
    return float(np.mean(d <= radius))


def plan_trajectories(cfg: SynthConfig, net: TrailNetwork, height: np.ndarray,
                      counts: dict[str, int], seed: int, zoned: bool = True) -> list[PlannedTrajectory]:
    """Drive ``counts[split]`` trajectories of ``cfg.splits.frames_of(split)`` images per split."""
    d, sp = cfg.drive, cfg.splits
    zones = zone_edges(net, cfg.world.size) if zoned else {}
    out = []
    for si, split in enumerate(("train", "val", "test")):
        allowed = zones.get(split, np.ones(len(net.edges), bool))
        if counts.get(split, 0) and not allowed.any():
            raise ConfigError(f"no trail edge in the {split} zone; use a larger world or more trail nodes")
        duration = (sp.frames_of(split) - 1) / d.camera_rate
        length = duration * d.speed_max * 1.2 + 60.0
        for k in range(counts.get(split, 0)):
            rng = np.random.default_rng([seed, si, k])
            start = _largest_component_node(net, allowed, rng)
            route = plan_route(rng, net, length, allowed, start)
            traj = drive(rng, route, d, duration, height, cfg.world.height_res)
            out.append(PlannedTrajectory(f"{split}_{k:02d}", split, traj))
    return out
