"""Ground albedo driven by real NAIP aerial imagery, one raster per "day".

The USDA NAIP tiles of the land-cover folder (``bevloc synth --landcover DIR``, ``$BEVLOC_LANDCOVER``,
else the project's ``../shared/data/naip/``; see ``landcover``) show one place in different years.
A world takes a window of that place (chosen by its seed) and, for each day, that year's colours
and land cover: water where the near-infrared band is dark, vegetation vigour from NDVI. Two
different years for the ground day and the map day give a real seasonal/land-cover gap; on top
the map day gets a configurable seasonal hue shift. Trails, roads, forest floor, mud and
procedural detail are painted over the NAIP colours. Without NAIP data a procedural land
cover is used instead (``bevloc synth`` says which it used).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .landcover import naip_tiles, resolve_landcover
from .terrain import fbm

__all__ = ["NaipWindow", "load_naip_window", "paint_albedo", "season_shift"]

log = logging.getLogger(__name__)

FOREST_FLOOR = np.array([0.19, 0.18, 0.11], np.float32)
DIRT = np.array([0.43, 0.35, 0.25], np.float32)
GRAVEL = np.array([0.56, 0.53, 0.48], np.float32)
MUD = np.array([0.27, 0.22, 0.16], np.float32)
WATER = np.array([0.09, 0.14, 0.16], np.float32)


@dataclass(frozen=True)
class NaipWindow:
    """One year's colours and land cover for the world's window, at NAIP's 5 m/px."""

    rgb: np.ndarray  #: (h, w, 3) float32 0..1, north-up
    water: np.ndarray  #: (h, w) float32 0..1 water likelihood
    ndvi: np.ndarray  #: (h, w) float32 -1..1
    source: str  #: file name, or "procedural"


_AUTO = "auto"


def _year_of(p: Path) -> int | None:
    m = re.search(r"_((?:19|20)\d{2})\d{4}\.tif$", p.name)
    return int(m.group(1)) if m else None


def _naip_path(year: int, d: Path | None) -> Path | None:
    """The tile of ``year`` in folder ``d`` (None: no folder); a year missing there takes the
    nearest year present (the first tile when no name carries a year)."""
    if d is None:
        return None
    hits = sorted(d.glob(f"m_*_{year}*.tif"))
    if hits:
        return hits[0]
    tiles = naip_tiles(d)
    if not tiles:
        return None
    dated = [(abs(y - year), y, p) for p in tiles if (y := _year_of(p)) is not None]
    best = min(dated)[2] if dated else tiles[0]
    log.info("NAIP year %s not in %s: using %s", year, d, best.name)
    return best


def _default_naip_dir() -> Path | None:
    return resolve_landcover(None).naip_dir


def _read(path: Path) -> np.ndarray:
    import rasterio

    with rasterio.open(path) as ds:
        return ds.read().astype(np.float32)  # (4, H, W)


def _tile(a: np.ndarray, n: int) -> np.ndarray:
    """Mirror-tile a (B, H, W) stack until both extents are >= n."""
    while a.shape[1] < n:
        a = np.concatenate([a, a[:, ::-1]], axis=1)
    while a.shape[2] < n:
        a = np.concatenate([a, a[:, :, ::-1]], axis=2)
    return a


def load_naip_window(year: int, size_m: float, seed: int, layout_year: int | None = None,
                     naip_dir: Path | None | str = _AUTO) -> NaipWindow:
    """The ``size_m`` square window (same place for every year given ``seed``) of NAIP ``year``,
    chosen among random windows for little nodata and little open water (the robot drives
    there); worlds larger than the tile are mirrored. Procedural when the data is absent.
    The window is chosen on ``layout_year``'s image (default ``year``), so two years loaded with
    the same ``seed`` and ``layout_year`` show the same place. ``naip_dir``: the folder of tiles,
    None for procedural land cover, ``"auto"`` for ``landcover.resolve_landcover()``'s choice."""
    if isinstance(naip_dir, str):
        naip_dir = _default_naip_dir() if naip_dir == _AUTO else Path(naip_dir)
    path = _naip_path(year, naip_dir)
    rng = np.random.default_rng(seed + 7)
    n = max(4, int(round(size_m / 5.0)))
    if path is None:
        if naip_dir is not None:
            log.warning("no NAIP tile in %s: using procedural land cover", naip_dir)
        r2 = np.random.default_rng(seed * 31 + year)
        veg = fbm(r2, (n, n), scale_px=max(4.0, n / 3))
        wet = fbm(r2, (n, n), scale_px=max(4.0, n / 4))
        rgb = np.stack([0.36 - 0.08 * veg, 0.40 + 0.05 * veg, 0.26 - 0.04 * veg], axis=-1)
        return NaipWindow(rgb.astype(np.float32), np.clip((wet - 0.75) * 6, 0, 1).astype(np.float32),
                          (0.4 + 0.3 * veg).astype(np.float32), "procedural")
    a = _tile(_read(path), n)
    lay_path = _naip_path(layout_year, naip_dir) if layout_year is not None else None
    lay = _tile(_read(lay_path), n) if lay_path is not None else a
    H, W = min(a.shape[1], lay.shape[1]), min(a.shape[2], lay.shape[2])
    a, lay = a[:, :H, :W], lay[:, :H, :W]
    valid = a[:4].min(axis=0) > 0
    lay_valid = lay[:4].min(axis=0) > 0
    wet = lay[3] < 0.22 * 255
    best, best_score = (0, 0), -np.inf
    for _ in range(24):  # prefer windows without nodata and with little open water
        r0, c0 = int(rng.integers(0, H - n + 1)), int(rng.integers(0, W - n + 1))
        win_ok = lay_valid[r0:r0 + n, c0:c0 + n]
        score = float(win_ok.mean()) - 3.0 * float(wet[r0:r0 + n, c0:c0 + n][win_ok].mean() if win_ok.any() else 0)
        if score > best_score:
            best, best_score = (r0, c0), score
    r0, c0 = best
    win = a[:, r0:r0 + n, c0:c0 + n] / 255.0
    ok = valid[r0:r0 + n, c0:c0 + n]
    fill = np.array([np.median(b[ok]) if ok.any() else 0.4 for b in win], np.float32)
    win = np.where(ok[None], win, fill[:, None, None])
    r, g, b, nir = win
    ndvi = (nir - r) / (nir + r + 1e-6)
    water = np.clip((0.22 - nir) / 0.08, 0.0, 1.0)
    return NaipWindow(np.stack([r, g, b], -1).astype(np.float32), water.astype(np.float32),
                      ndvi.astype(np.float32), path.name)


def _up(a: np.ndarray, n: int) -> np.ndarray:
    return cv2.resize(a, (n, n), interpolation=cv2.INTER_CUBIC)


def season_shift(rgb: np.ndarray, amount: float) -> np.ndarray:
    """Late summer -> early autumn: greens drift towards yellow-brown and lose saturation.
    ``rgb`` float32 (..., 3) 0..1; ``amount`` 0..1."""
    if amount <= 0:
        return rgb
    u8 = (np.clip(rgb, 0, 1) * 255).astype(np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(u8, cv2.COLOR_RGB2HSV).astype(np.float32)
    green = np.clip(1.0 - np.abs(hsv[..., 0] - 45.0) / 30.0, 0.0, 1.0)  # OpenCV hue: green ~ 45-60
    hsv[..., 0] -= amount * 22.0 * green
    hsv[..., 1] *= 1.0 - 0.25 * amount
    hsv[..., 2] *= 1.0 + 0.10 * amount
    hsv = np.clip(hsv, 0, [179, 255, 255]).astype(np.uint8)
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).astype(np.float32) / 255.0
    return out.reshape(rgb.shape)


def paint_albedo(rng: np.random.Generator, naip: NaipWindow, n: int, res: float,
                 forest: np.ndarray, trail_dist: np.ndarray, trail_kind: np.ndarray,
                 height: np.ndarray, season: float = 0.0) -> np.ndarray:
    """Ground albedo uint8 (n, n, 3) for one day.

    ``forest`` (any shape, 0..1 canopy density), ``trail_dist``/``trail_kind`` (from
    ``trails.trail_distance`` at ``res``), ``height`` (terrain, any resolution) are resampled to
    (n, n). ``season`` is the map day's seasonal shift (0 on the ground day)."""
    base = _up(naip.rgb, n)
    vigour = np.clip(_up(naip.ndvi, n), -0.2, 0.8)[..., None]
    # NAIP at 5 m/px is smooth: add grass/soil mottling at ~6 m and ~1 m
    d1 = fbm(rng, (n, n), scale_px=6.0 / res, octaves=3)[..., None]
    d2 = fbm(rng, (n, n), scale_px=1.2 / res, octaves=2)[..., None]
    alb = base * (1.0 + 0.16 * d1 + 0.08 * d2)
    alb = alb * (0.9 + 0.25 * vigour)
    f = np.clip(_up(forest.astype(np.float32), n), 0, 1)[..., None]
    alb = alb * (1 - 0.7 * f) + FOREST_FLOOR * (0.9 + 0.2 * d1) * (0.7 * f)
    water = np.clip(_up(naip.water, n), 0, 1)
    low = _up(height, n)
    low = (low - low.min()) / max(float(np.ptp(low)), 1e-6)
    wet = np.clip(water * 1.6 + (0.15 - low) * 2.0 * (d1[..., 0] > 0.3), 0, 1)[..., None]
    shore = np.clip(wet * 2.0, 0, 1) * (1 - np.clip(wet * 1.4 - 0.4, 0, 1))
    alb = alb * (1 - 0.8 * shore) + MUD * 0.8 * shore
    deep = np.clip(water * 1.5 - 0.5, 0, 1)[..., None]
    alb = alb * (1 - deep) + WATER * deep
    # trails and roads with a soft 0.5 m edge and tyre-track mottling
    t = np.clip(1.0 - trail_dist / 0.5, 0.0, 1.0)[..., None]
    surf = np.where((trail_kind == 1)[..., None], GRAVEL, DIRT) * (1.0 + 0.12 * d2 + 0.08 * d1)
    puddle = np.clip((d1 - 0.55) * 4.0, 0, 1) * (trail_kind == 0)[..., None]
    surf = surf * (1 - puddle) + MUD * puddle
    alb = alb * (1 - t) + surf * t
    if season > 0:
        alb = season_shift(alb, season)
    return (np.clip(alb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
