"""Assemble one synthetic world: terrain, trails, objects, and two "days" (ground and map).

The ground day is what the robot's camera sees; the map day is what the aerial map shows: another
NAIP year for the albedo, a seasonal colour shift, another sun (so other shading and cast
shadows), some trees gone and crowns grown. ``DomainGapConfig.strength`` blends the map day
between the ground day (0) and the full gap (1).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .. import _core
from .config import SynthConfig
from .landcover import LandCover, resolve_landcover
from .objects import ELLIPSOID, TREE, TreeStats, place_objects, tree_statistics
from .shadows import cast_shadow, sun_vector
from .terrain import fbm, make_height, raster_shape
from .textures import NaipWindow, load_naip_window, paint_albedo, season_shift
from .trails import ROAD, TrailNetwork, make_trails, trail_distance

__all__ = ["Day", "World", "build_world", "make_scene"]

SKY = np.array([0.62, 0.72, 0.86], np.float32)


@dataclass(frozen=True)
class Day:
    """Everything that differs between the ground day and the map day."""

    albedo: np.ndarray  #: (Ha, Wa, 3) uint8 ground albedo, north-up
    objects: np.ndarray  #: (N, 12) float32 renderer object table
    sun: np.ndarray  #: (3,) float64 unit vector to the sun, ENU
    shadow: np.ndarray  #: (Hs, Ws) float32 direct-sun multiplier on the ground
    naip_source: str  #: NAIP file (or "procedural") behind the albedo


@dataclass(frozen=True)
class World:
    """A generated world in local ENU metres (origin = SW corner)."""

    config: SynthConfig
    height: np.ndarray  #: (Hh, Wh) float32 terrain height, m, at config.world.height_res
    trails: TrailNetwork
    ground: Day
    map_day: Day
    tree_stats: TreeStats
    landcover: LandCover | None = None  #: where the NAIP land cover and crown statistics came from

    @property
    def size(self) -> float:
        return self.config.world.size


@functools.lru_cache(maxsize=4)
def _stats(hag: Path | None) -> TreeStats:
    return tree_statistics(hag)


def _blend_naip(a: NaipWindow, b: NaipWindow, t: float) -> NaipWindow:
    return NaipWindow((1 - t) * a.rgb + t * b.rgb, (1 - t) * a.water + t * b.water,
                      (1 - t) * a.ndvi + t * b.ndvi, b.source if t > 0 else a.source)


def _forest(rng: np.random.Generator, size: float, fraction: float, water: np.ndarray) -> np.ndarray:
    """Forest density 0..1 at 5 m/px: smooth patches covering ``fraction`` of the land."""
    n = raster_shape(size, 5.0)[0]
    noise = fbm(rng, (n, n), scale_px=30.0, octaves=4)
    q = np.quantile(noise, 1.0 - fraction)
    f = np.clip((noise - q) / 0.12 + 0.5, 0, 1)
    w = cv2.resize(water, (n, n), interpolation=cv2.INTER_LINEAR)
    return (f * (1 - np.clip(w * 2, 0, 1))).astype(np.float32)


def _map_objects(rng: np.random.Generator, obj: np.ndarray, cfg: SynthConfig) -> np.ndarray:
    """Vegetation change and autumn colours for the map day."""
    s = cfg.gap.strength
    out = obj.copy()
    veg = (out[:, 0] == TREE) | ((out[:, 0] == ELLIPSOID) & (out[:, 10] > 0.7))
    gone = veg & (rng.uniform(size=len(out)) < cfg.gap.tree_removal * s)
    grow = np.exp(rng.normal(0.0, cfg.gap.crown_growth * s, len(out)))
    trees = out[:, 0] == TREE
    out[trees, 4] *= grow[trees]
    out[trees, 5] *= grow[trees]
    turn = trees & (rng.uniform(size=len(out)) < cfg.gap.season_shift * s)
    autumn = np.array([[0.55, 0.42, 0.12], [0.62, 0.28, 0.10], [0.45, 0.40, 0.16]], np.float32)
    pick = autumn[rng.integers(0, 3, len(out))]
    mix = rng.uniform(0.4, 0.9, (len(out), 1)).astype(np.float32)
    out[turn, 7:10] = (1 - mix[turn]) * out[turn, 7:10] + mix[turn] * pick[turn]
    rest = veg & ~turn
    out[rest, 7:10] = season_shift(out[rest, 7:10], cfg.gap.season_shift * s)
    return out[~gone]


def build_world(cfg: SynthConfig) -> World:
    """Generate the world of ``cfg`` (deterministic by ``cfg.seed``)."""
    w, g = cfg.world, cfg.gap
    seeds = np.random.SeedSequence(cfg.seed).spawn(8)
    rng = [np.random.default_rng(s) for s in seeds]
    height = make_height(rng[0], w.size, w.height_res, w.relief)
    net = make_trails(rng[1], w.size, w.trail_nodes_per_km2, w.trail_width, w.road_width)
    n_alb = raster_shape(w.size, w.albedo_res)[0]
    tdist, tkind = trail_distance(net, w.size, w.albedo_res)
    lc = resolve_landcover(w.landcover)
    naip_g = load_naip_window(w.naip_year, w.size, cfg.seed, naip_dir=lc.naip_dir)
    naip_m = _blend_naip(naip_g, load_naip_window(g.naip_year, w.size, cfg.seed, layout_year=w.naip_year, naip_dir=lc.naip_dir),
                         g.strength)
    stats = _stats(lc.hag)
    forest = _forest(rng[2], w.size, w.forest_fraction, naip_g.water)
    water = cv2.resize(naip_g.water, forest.shape[::-1], interpolation=cv2.INTER_LINEAR)
    roads = [p for p, k in zip(net.polylines, net.kind) if k == ROAD]
    road_xy = np.concatenate(roads) if roads else np.zeros((0, 2))
    n_build = int(round(w.buildings * (w.size / 1000.0) ** 2))
    obj_g = place_objects(rng[3], stats, w.size, forest, water, tdist, w.albedo_res, height,
                          w.height_res, w.tree_density_scale, w.bush_density, w.rock_density,
                          n_build, road_xy)
    obj_m = _map_objects(rng[4], obj_g, cfg)
    sun_g = sun_vector(w.sun_azimuth_deg, w.sun_elevation_deg)
    az = w.sun_azimuth_deg + g.strength * (g.sun_azimuth_deg - w.sun_azimuth_deg)
    el = w.sun_elevation_deg + g.strength * (g.sun_elevation_deg - w.sun_elevation_deg)
    sun_m = sun_vector(az, el)
    alb_g = paint_albedo(rng[5], naip_g, n_alb, w.albedo_res, forest, tdist, tkind, height)
    # the same texture-detail stream for both days: only the day's colours/land cover differ
    alb_m = paint_albedo(np.random.default_rng(seeds[5]), naip_m, n_alb, w.albedo_res, forest, tdist, tkind, height,
                         season=g.season_shift * g.strength)
    ground = Day(alb_g, obj_g, sun_g, cast_shadow(obj_g, w.size, w.shadow_res, sun_g), naip_g.source)
    mday = Day(alb_m, obj_m, sun_m, cast_shadow(obj_m, w.size, w.shadow_res, sun_m), naip_m.source)
    return World(cfg, height, net, ground, mday, stats, lc)


def make_scene(world: World, day: Day):
    """The Rust renderer (``bevloc._core.Scene``) for one day of ``world``."""
    w = world.config.world
    return _core.Scene(world.height, w.height_res, day.albedo, w.albedo_res, day.objects,
                       sky=SKY, sun_dir=day.sun.astype(np.float64), ambient=0.35,
                       shadow=day.shadow, shadow_res=w.shadow_res)
