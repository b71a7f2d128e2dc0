"""Trees, bushes, rocks and buildings, with tree statistics measured on a real canopy model.

``tree_statistics`` reads the 2 m/px height-above-ground raster ``elevation/hag.tif`` (a wooded
area, crowns 5-25 m): crown tops are local maxima above 3 m in a 6 m window of the lightly smoothed raster, a crown's radius is
the median, over 8 directions, of the distance from the top to the crown edge (below 60 % of the
top height, or climbing again into the next crown), and spacing is the nearest-neighbour distance
between tops. Trees are then drawn by resampling those (height,
radius) pairs. Objects are rows of the renderer's (N, 12) table (see the synth contract).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter, maximum_filter, uniform_filter
from scipy.spatial import cKDTree

from .landcover import shared_data_dir
from .terrain import sample_bilinear

__all__ = ["TreeStats", "tree_statistics", "place_objects", "TREE", "ELLIPSOID", "BUILDING"]

log = logging.getLogger(__name__)
TREE, ELLIPSOID, BUILDING = 0, 1, 2


@dataclass(frozen=True)
class TreeStats:
    """Crown statistics of a real canopy."""

    heights: np.ndarray  #: (N,) crown top heights above ground, m
    radii: np.ndarray  #: (N,) crown radii, m (paired with heights)
    spacing: float  #: median nearest-neighbour distance between crown tops, m
    density: float  #: crown tops per m^2 of canopy-covered ground
    source: str  #: "hag.tif" or "default"


def tree_statistics(path: Path | None | str = "auto") -> TreeStats:
    """Measure crowns on the height-above-ground raster ``path`` (``"auto"``:
    ``<shared data>/elevation/hag.tif``); documented defaults when it is None or absent."""
    if isinstance(path, str):
        path = shared_data_dir() / "elevation" / "hag.tif" if path == "auto" else Path(path)
    if path is None or not path.is_file():
        if path is not None:
            log.warning("%s not found: using default crown statistics", path)
        rng = np.random.default_rng(0)
        h = np.clip(rng.normal(13.0, 4.5, 400), 4.0, 28.0)
        return TreeStats(h, 0.25 * h + rng.normal(1.0, 0.6, 400).clip(0.2), 7.0, 0.012, "default")
    import rasterio

    with rasterio.open(path) as ds:
        hag = ds.read(1).astype(np.float64)
        res = float(ds.res[0])
        nod = ds.nodata
    hag = np.where((hag == nod) | ~np.isfinite(hag), 0.0, hag)
    smooth = gaussian_filter(hag, 1.0)
    rough = np.sqrt(np.maximum(uniform_filter(hag**2, 3) - uniform_filter(hag, 3) ** 2, 0.0))
    tops = (smooth == maximum_filter(smooth, size=3)) & (hag > 3.0) & (hag < 40.0)
    tops &= rough > 0.3  # flat roofs are buildings, not crowns
    rr, cc = np.nonzero(tops)
    heights, radii = hag[rr, cc], []
    dirs = np.array([[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    steps = np.arange(1, 13) * 0.5  # pixels
    for r, c, top in zip(rr, cc, heights):
        ends = []
        for d in dirs:  # march to the crown edge: below 60 % of the top, or rising into the next crown
            pr = np.clip(np.round(r + steps * d[0]).astype(int), 0, hag.shape[0] - 1)
            pc = np.clip(np.round(c + steps * d[1]).astype(int), 0, hag.shape[1] - 1)
            prof = hag[pr, pc]
            rising = np.r_[False, np.diff(prof) > 0.3]
            stop = (prof < 0.6 * top) | rising
            ends.append(steps[np.argmax(stop)] - 0.5 if stop.any() else steps[-1])
        radii.append(float(np.median(ends)) * res)
    pts = np.stack([rr, cc], 1) * res
    d, _ = cKDTree(pts).query(pts, k=2)
    canopy_area = float((hag > 2.0).sum()) * res * res
    # 2 m pixels merge touching crowns: bound radii by a crown-width allometry (<= 0.45 h)
    heights = np.asarray(heights, np.float64)
    return TreeStats(heights, np.clip(np.asarray(radii), 1.0, 0.45 * heights),
                     float(np.median(d[:, 1])), len(rr) / max(canopy_area, 1.0), "hag.tif")


def _forest_density_at(forest: np.ndarray, size: float, xy: np.ndarray) -> np.ndarray:
    return sample_bilinear(forest, size / forest.shape[0], xy)


def place_objects(rng: np.random.Generator, stats: TreeStats, size: float, forest: np.ndarray,
                  water: np.ndarray, trail_dist: np.ndarray, trail_res: float, height: np.ndarray,
                  height_res: float, density_scale: float, bush_density: float,
                  rock_density: float, n_buildings: int, road_xy: np.ndarray) -> np.ndarray:
    """The renderer's object table (N, 12) float32 for the ground day.

    ``forest``/``water`` are 0..1 rasters over the world (any resolution), ``trail_dist`` the
    distance to the nearest trail (m) at ``trail_res``, ``road_xy`` (M, 2) road centre points
    (buildings stand beside roads)."""
    area = size * size
    lam = stats.density * density_scale
    n_cand = rng.poisson(lam * area)
    xy = rng.uniform(0, size, (n_cand, 2))
    keep = rng.uniform(size=n_cand) < _forest_density_at(forest, size, xy)
    keep &= _forest_density_at(water, size, xy) < 0.3
    xy = xy[keep]
    pick = rng.integers(0, len(stats.heights), len(xy))
    top = stats.heights[pick] * rng.uniform(0.9, 1.1, len(xy))
    rad = stats.radii[pick] * rng.uniform(0.85, 1.15, len(xy))
    clear = sample_bilinear(trail_dist, trail_res, xy)
    keep = clear > 0.6 + 0.35 * rad  # trunks off the trail, crowns may overhang it
    xy, top, rad = xy[keep], top[keep], rad[keep]
    crown_b = np.clip(top * rng.uniform(0.25, 0.38, len(xy)), 1.0, None)  # half crown depth
    trunk_h = np.clip(top - 2 * crown_b, 1.2, None)
    z = sample_bilinear(height, height_res, xy)
    green = np.stack([rng.uniform(0.10, 0.22, len(xy)), rng.uniform(0.22, 0.36, len(xy)),
                      rng.uniform(0.06, 0.14, len(xy))], 1)
    trees = np.column_stack([np.full(len(xy), TREE), xy, z, rad, crown_b, trunk_h, green,
                             0.12 + 0.012 * top, rng.uniform(0.3, 0.9, len(xy))])
    # bushes: more at forest edges and beside trails; rocks anywhere dry
    nb = rng.poisson(bush_density * area / 1e4)
    bxy = rng.uniform(0, size, (nb, 2))
    f = _forest_density_at(forest, size, bxy)
    near = sample_bilinear(trail_dist, trail_res, bxy)
    pb = 0.35 + 0.65 * (4 * f * (1 - f)) + 0.5 * (near < 6.0)
    ok = (rng.uniform(size=nb) < np.clip(pb, 0, 1)) & (near > 0.8) & (_forest_density_at(water, size, bxy) < 0.3)
    bxy = bxy[ok]
    ba = rng.uniform(0.5, 1.6, len(bxy))
    bushes = np.column_stack([np.full(len(bxy), ELLIPSOID), bxy, sample_bilinear(height, height_res, bxy), ba,
                              ba * rng.uniform(0.45, 0.8, len(bxy)), np.zeros(len(bxy)),
                              rng.uniform(0.12, 0.24, len(bxy)), rng.uniform(0.22, 0.34, len(bxy)),
                              rng.uniform(0.05, 0.12, len(bxy)), np.full(len(bxy), 0.8),
                              rng.uniform(0.4, 0.9, len(bxy))])
    nr = rng.poisson(rock_density * area / 1e4)
    rxy = rng.uniform(0, size, (nr, 2))
    rxy = rxy[sample_bilinear(trail_dist, trail_res, rxy) > 0.7]
    ra = rng.lognormal(np.log(0.45), 0.45, len(rxy)).clip(0.15, 2.0)
    grey = rng.uniform(0.32, 0.55, len(rxy))
    rocks = np.column_stack([np.full(len(rxy), ELLIPSOID), rxy, sample_bilinear(height, height_res, rxy), ra,
                             ra * rng.uniform(0.5, 0.8, len(rxy)), np.zeros(len(rxy)), grey,
                             grey * 0.97, grey * 0.92, np.full(len(rxy), 0.6), rng.uniform(0.2, 0.6, len(rxy))])
    builds = _buildings(rng, n_buildings, road_xy, size, height, height_res)
    out = np.concatenate([trees, bushes, rocks, builds]).astype(np.float32)
    return _clear_buildings(out)


def _buildings(rng, n, road_xy, size, height, height_res) -> np.ndarray:
    rows = []
    for _ in range(n if len(road_xy) > 2 else 0):
        i = int(rng.integers(1, len(road_xy) - 1))
        d = road_xy[i + 1] - road_xy[i - 1]
        yaw = float(np.arctan2(d[1], d[0]))
        hx, hy = rng.uniform(3.0, 9.0), rng.uniform(2.5, 6.0)
        side = rng.choice([-1.0, 1.0]) * (hy + rng.uniform(6.0, 14.0))
        c = road_xy[i] + side * np.array([-np.sin(yaw), np.cos(yaw)])
        if not (10 < c[0] < size - 10 and 10 < c[1] < size - 10):
            continue
        roof = rng.choice([[0.45, 0.18, 0.14], [0.35, 0.36, 0.38], [0.55, 0.52, 0.48]])
        z = float(sample_bilinear(height, height_res, c[None])[0]) - 0.3
        rows.append([BUILDING, c[0], c[1], z, hx, hy, rng.uniform(3.5, 7.0), *roof, yaw, 0.0])
    return np.asarray(rows, np.float64).reshape(-1, 12)


def _clear_buildings(obj: np.ndarray) -> np.ndarray:
    """Drop vegetation and rocks standing inside (or within 3 m of) a building footprint."""
    b = obj[obj[:, 0] == BUILDING]
    if len(b) == 0:
        return obj
    keep = np.ones(len(obj), bool)
    for row in b:
        c, s = np.cos(row[10]), np.sin(row[10])
        dx, dy = obj[:, 1] - row[1], obj[:, 2] - row[2]
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        inside = (np.abs(lx) < row[4] + 3.0 + obj[:, 4]) & (np.abs(ly) < row[5] + 3.0 + obj[:, 4])
        keep &= ~inside | (obj[:, 0] == BUILDING)
    return obj[keep]
