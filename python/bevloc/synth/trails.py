"""The trail network: junctions, meandering single-track trails and a few dirt roads.

Junctions are spread by dart throwing, connected by their Delaunay triangulation's minimum
spanning tree plus the shortest remaining Delaunay edges (loops, as real trail systems have).
The shortest west-east and south-north paths through the graph become gravel roads (wider,
straighter). Each edge is a polyline from its first to its second junction (world metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra, minimum_spanning_tree
from scipy.spatial import Delaunay

__all__ = ["TrailNetwork", "make_trails", "trail_distance"]

TRAIL, ROAD = 0, 1


@dataclass(frozen=True)
class TrailNetwork:
    """Junctions and the trails between them, in world metres (ENU, SW-corner origin)."""

    nodes: np.ndarray  #: (N, 2) junction positions
    edges: np.ndarray  #: (E, 2) int junction indices (polyline runs from edges[e, 0] to [e, 1])
    polylines: tuple[np.ndarray, ...]  #: E arrays (M_e, 2), ~2 m point spacing
    kind: np.ndarray  #: (E,) int: 0 = trail (dirt single track), 1 = road (gravel)
    width: np.ndarray  #: (E,) float widths, m

    def neighbours(self, node: int) -> list[tuple[int, int]]:
        """(edge index, other node) pairs at a junction."""
        out = []
        for e, (a, b) in enumerate(self.edges):
            if a == node:
                out.append((e, int(b)))
            elif b == node:
                out.append((e, int(a)))
        return out

    def oriented(self, e: int, start: int) -> np.ndarray:
        """Polyline of edge ``e`` running away from junction ``start``."""
        p = self.polylines[e]
        return p if int(self.edges[e, 0]) == start else p[::-1]


def _dart_throw(rng: np.random.Generator, size: float, n: int, margin: float) -> np.ndarray:
    min_d = 0.7 * size / np.sqrt(max(n, 1))
    pts: list[np.ndarray] = []
    for _ in range(n * 60):
        if len(pts) >= n:
            break
        p = rng.uniform(margin, size - margin, 2)
        if all(np.hypot(*(p - q)) >= min_d for q in pts):
            pts.append(p)
    return np.asarray(pts)


def _meander(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, amp: float, size: float,
             margin: float) -> np.ndarray:
    """A smooth wandering polyline from a to b (end points exact), ~2 m spacing."""
    length = float(np.hypot(*(b - a)))
    n = max(3, int(length / 2.0))
    t = np.linspace(0.0, 1.0, n)
    normal = np.array([-(b - a)[1], (b - a)[0]]) / max(length, 1e-9)
    noise = gaussian_filter1d(rng.standard_normal(n), sigma=max(1.0, n / 8), mode="nearest")
    noise /= max(float(np.abs(noise).max()), 1e-9)
    off = amp * length * noise * np.sin(np.pi * t)  # zero at both junctions
    pts = a[None] + t[:, None] * (b - a)[None] + off[:, None] * normal[None]
    return np.clip(pts, margin * 0.5, size - margin * 0.5)


def make_trails(rng: np.random.Generator, size: float, nodes_per_km2: float, trail_width: float,
                road_width: float) -> TrailNetwork:
    """Generate the network for a square world of ``size`` metres."""
    margin = min(40.0, 0.08 * size)
    n = max(6, int(round(nodes_per_km2 * (size / 1000.0) ** 2)))
    nodes = _dart_throw(rng, size, n, margin)
    tri = Delaunay(nodes)
    pairs = set()
    for s in tri.simplices:
        for i in range(3):
            a, b = sorted((int(s[i]), int(s[(i + 1) % 3])))
            pairs.add((a, b))
    cand = np.array(sorted(pairs))
    length = np.hypot(*(nodes[cand[:, 0]] - nodes[cand[:, 1]]).T)
    g = coo_matrix((length, (cand[:, 0], cand[:, 1])), shape=(len(nodes),) * 2)
    mst = minimum_spanning_tree(g).tocoo()
    chosen = {tuple(sorted((int(i), int(j)))) for i, j in zip(mst.row, mst.col)}
    rest = [k for k in np.argsort(length) if tuple(cand[k]) not in chosen]
    for k in rest[: int(0.35 * len(rest))]:
        chosen.add(tuple(cand[k]))
    edges = np.array(sorted(chosen), dtype=np.int64)
    elen = np.hypot(*(nodes[edges[:, 0]] - nodes[edges[:, 1]]).T)
    kind = np.zeros(len(edges), np.int64)
    # roads: shortest paths between the extreme junctions west-east and south-north
    ge = coo_matrix((elen, (edges[:, 0], edges[:, 1])), shape=(len(nodes),) * 2)
    lookup = {(int(a), int(b)): e for e, (a, b) in enumerate(edges)}
    for axis in (0, 1) if size >= 500 else (0,):
        src, dst = int(np.argmin(nodes[:, axis])), int(np.argmax(nodes[:, axis]))
        _, pred = dijkstra(ge, directed=False, indices=src, return_predecessors=True)
        v = dst
        while v != src and pred[v] >= 0:
            u = int(pred[v])
            kind[lookup[tuple(sorted((u, v)))]] = ROAD
            v = u
    polylines = tuple(
        _meander(rng, nodes[a], nodes[b], 0.03 if kind[e] == ROAD else 0.12, size, margin)
        for e, (a, b) in enumerate(edges))
    width = np.where(kind == ROAD, road_width, trail_width).astype(np.float64)
    return TrailNetwork(nodes, edges, polylines, kind, width)


def trail_distance(net: TrailNetwork, size: float, res: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) from each raster pixel to the nearest trail/road EDGE (0 on the trail), and
    the kind painted at each pixel (-1 off-trail). Raster convention of ``terrain``."""
    n = max(2, int(round(size / res)))
    mask = np.zeros((n, n), np.uint8)
    kind = np.full((n, n), -1, np.int8)
    order = np.argsort(net.kind)  # roads painted last win
    for e in order:
        p = net.polylines[e]
        pix = np.stack([p[:, 0] / res - 0.5, n - p[:, 1] / res - 0.5], axis=1)
        pts = np.round(pix * 16).astype(np.int32).reshape(-1, 1, 2)
        thick = max(1, int(round(net.width[e] / res)))
        layer = np.zeros_like(mask)
        cv2.polylines(layer, [pts], False, 1, thickness=thick, lineType=cv2.LINE_8, shift=4)
        mask |= layer
        kind[layer > 0] = net.kind[e]
    dist = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 5) * res
    return dist.astype(np.float32), kind
