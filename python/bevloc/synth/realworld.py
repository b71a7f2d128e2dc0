"""A synthetic world whose ground is a real orthophoto (``bevloc synth --orthophotos``).

World frame: local ENU metres with the origin at the south-west corner of a square that holds
the orthophoto plus ``RealConfig.pad_m`` of margin on every side (the margin continues the image
by mirroring, so the horizon is not a cliff; the robot never drives there). ``crs_origin`` is the
CRS position of that corner, so world ``(x, y)`` is ``crs_origin + (x, y)`` in the place's CRS.

* **Albedo**: the orthophoto itself at its resolution, resampled to ``RealConfig.work_res`` when
  finer, divided by the renderer's lit-ground factor (ambient + sun) so that open ground renders
  in the photo's own colours; nodata holes are filled with a blur of their surroundings.
* **Vegetation**: NDVI from the near-infrared band when the file has one, else an excess-green
  colour index; trees are vegetation that is also textured or dark (crowns with their own shade;
  lawns and fields are smooth), cleaned by morphology (``vegetation``).
* **Trees**: crowns packed greedily into the tree mask, largest first (``place_trees``): the
  radius is the room the mask gives (distance transform) capped by a radius drawn from the real
  canopy's crowns (``objects.tree_statistics`` on ``hag.tif``), the height drawn from the real
  crowns of similar radius; colour = the photo under the crown. Under crowns the ground albedo is
  darkened towards forest floor and the cast-shadow raster (a high sun) shades it.
* **Drivable ground**: valid imagery (of the ground date and of the map date) at least
  ``edge_margin_m`` from its edge, minus water and vegetation-free holes, minus trunks (trunk
  radius + ``trunk_clearance_m``) and the inner 75 % of crowns whose base is lower than ``low_crown_m``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.ndimage import binary_erosion

from .. import _core
from .config import RealConfig, SynthConfig
from .objects import TREE, TreeStats
from .ortho import PlaceImage
from .shadows import cast_shadow, sun_vector
from .terrain import make_height, sample_bilinear
from .textures import FOREST_FLOOR, season_shift

__all__ = ["RealWorld", "vegetation", "place_trees", "appearance_change", "build_real_world", "make_real_scene", "SKY"]

SKY = np.array([0.62, 0.72, 0.86], np.float32)
CROWN_BRIGHTEN = 1.7  #: photo crown colour (sunlit and shaded leaves) -> crown albedo


@dataclass(frozen=True)
class RealWorld:
    """One orthophoto place as a renderable world (module docstring)."""

    config: SynthConfig  #: camera/drive/sensor settings; ``world.size``/``crs``/``crs_origin`` are this place's
    real: RealConfig
    height: np.ndarray  #: (n, n) float32 terrain, m, at ``real.height_res``
    albedo: np.ndarray  #: (Na, Na, 3) uint8 ground albedo at ``albedo_res``
    albedo_res: float
    objects: np.ndarray  #: (N, 12) float32 renderer objects (trees)
    sun: np.ndarray  #: (3,) unit vector to the sun
    shadow: np.ndarray  #: (Ns, Ns) float32 direct-sun multiplier at ``real.shadow_res``
    pad: float  #: metres of margin west and south of the image (world x, y of its SW corner)
    image_size: tuple[float, float]  #: (width, height) of the imaged area, m
    valid: np.ndarray  #: (H, W) bool valid imagery of ground AND map date, at ``image_res``
    image_res: float
    tree_mask: np.ndarray  #: (Hc, Wc) bool classifier output at ``class_res`` (image extent)
    class_res: float
    free: np.ndarray  #: (Nn, Nn) bool drivable cells at ``nav_res`` (world square)
    nav_res: float

    @property
    def size(self) -> float:
        return self.config.world.size

    def trunks(self) -> np.ndarray:
        """(T, 3) trunk x, y (world m) and radius (m)."""
        t = self.objects[self.objects[:, 0] == TREE]
        return np.column_stack([t[:, 1], t[:, 2], t[:, 10]]).astype(np.float64)

    def image_valid_at(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: world points lie on valid imagery, at least ``margin`` m from invalid pixels
        or the image edge (nearest pixel)."""
        v = self.valid
        if margin > 0:  # distance to the nearest invalid pixel or outside the image
            d = cv2.distanceTransform(np.pad(v, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1] * self.image_res
            v = d >= margin
        u = np.floor((xy[:, 0] - self.pad) / self.image_res).astype(int)
        r = np.floor((self.pad + self.image_size[1] - xy[:, 1]) / self.image_res).astype(int)
        inside = (u >= 0) & (r >= 0) & (u < v.shape[1]) & (r < v.shape[0])
        out = np.zeros(len(xy), bool)
        out[inside] = v[r[inside], u[inside]]
        return out


def _disk(r: int) -> np.ndarray:
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return x * x + y * y <= r * r + 0.5


def _resize(a: np.ndarray, shape_hw: tuple[int, int], interp: int) -> np.ndarray:
    return cv2.resize(a, (shape_hw[1], shape_hw[0]), interpolation=interp)


def _at_res(a: np.ndarray, res: float, new_res: float, interp_down: int = cv2.INTER_AREA) -> np.ndarray:
    if abs(new_res - res) < 1e-9:
        return a
    h, w = a.shape[:2]
    shape = (max(2, int(round(h * res / new_res))), max(2, int(round(w * res / new_res))))
    return _resize(a, shape, interp_down if new_res > res else cv2.INTER_LINEAR)


def vegetation(img: PlaceImage, res: float, cfg: RealConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vegetation, tree, water) bool masks of ``img`` resampled to ``res`` m/px (module doc)."""
    rgb = _at_res(img.rgb, img.resolution, res).astype(np.float32) / 255.0
    valid = _at_res(img.valid.astype(np.uint8), img.resolution, res, cv2.INTER_NEAREST) > 0
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    lum = rgb.mean(axis=2)
    win = max(3, int(round(cfg.texture_window_m / res)) | 1)
    mu = cv2.blur(lum, (win, win))
    tex = np.sqrt(np.maximum(cv2.blur(lum * lum, (win, win)) - mu * mu, 0.0))  # (water test)
    if img.nir is not None:
        nir = _at_res(img.nir, img.resolution, res).astype(np.float32) / 255.0
        index = (nir - r) / (nir + r + 1e-6)
        veg = index > cfg.ndvi_threshold
        water = (nir < cfg.water_nir) & (index < 0.0)
    else:
        index = (2 * g - r - b) / (r + g + b + 1e-6)
        veg = (index > cfg.exg_threshold) & (g > 0.08)
        # open water: bluish, smooth and large (forest shade is bluish too, but textured)
        water = (b > r + 0.06) & (b >= g) & (tex < cfg.texture_threshold) & (lum > 0.08)
        n, lab, st, _ = cv2.connectedComponentsWithStats(water.astype(np.uint8), connectivity=8)
        big = np.flatnonzero(st[:, cv2.CC_STAT_AREA] * res * res >= cfg.min_water_area_m2)
        water &= np.isin(lab, big[big > 0])
    # crowns: vegetation that is textured (lawns and fields are smooth) or markedly darker than
    # the place's typical vegetation (a crown's own shade)
    ref = float(np.median(lum[veg & valid])) if (veg & valid).any() else 0.3
    # texture measured over the vegetation only, so a lawn's border with a road or roof is no crown
    vw = cv2.blur(veg.astype(np.float32), (win, win))
    vmu = cv2.blur(lum * veg, (win, win)) / np.maximum(vw, 1e-3)
    tex = np.sqrt(np.maximum(cv2.blur(lum * lum * veg, (win, win)) / np.maximum(vw, 1e-3) - vmu * vmu, 0.0))
    tree = veg & ((tex > cfg.texture_threshold) | (lum < cfg.dark_fraction * ref))
    k = max(1, int(round(cfg.tree_open_m / res)))
    tree8 = cv2.morphologyEx(tree.astype(np.uint8), cv2.MORPH_CLOSE, _disk(max(1, k // 2)).astype(np.uint8))
    tree8 = cv2.morphologyEx(tree8, cv2.MORPH_OPEN, _disk(k).astype(np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(tree8, connectivity=8)
    small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] * res * res < cfg.min_crown_area_m2)
    tree = (tree8 > 0) & ~np.isin(lab, small) & valid
    return veg & valid, tree, water & valid


def place_trees(rng: np.random.Generator, tree: np.ndarray, res: float, stats: TreeStats, rgb: np.ndarray,
                cfg: RealConfig) -> np.ndarray:
    """(N, 5) crowns [x, y, radius, top height, colour index] in IMAGE metres (x east from the
    image's west edge, y north from its south edge), packed into ``tree`` (H, W) at ``res``;
    ``rgb`` (H, W, 3) float 0..1 at the same grid gives the crown colours (returned as
    (N, 3) next to them via ``crown_colours``)."""
    H, W = tree.shape
    if not tree.any():
        return np.zeros((0, 7))
    dt = cv2.distanceTransform(tree.astype(np.uint8), cv2.DIST_L2, 5) * res
    step = max(1, int(round(cfg.crown_candidate_step_m / res)))
    rr, cc = np.mgrid[0:H:step, 0:W:step]
    rr = np.clip(rr + rng.integers(0, step, rr.shape), 0, H - 1).ravel()
    cc = np.clip(cc + rng.integers(0, step, cc.shape), 0, W - 1).ravel()
    ok = tree[rr, cc] & (dt[rr, cc] >= cfg.min_crown_radius_m)
    rr, cc = rr[ok], cc[ok]
    r_stat = np.clip(stats.radii, cfg.min_crown_radius_m, cfg.max_crown_radius_m)
    cap = rng.choice(r_stat, len(rr)) * rng.uniform(0.85, 1.15, len(rr))
    rad = np.minimum(dt[rr, cc] + 0.5 * res, cap)
    order = np.lexsort((rng.uniform(size=len(rr)), -rad))
    covered = np.zeros((H, W), np.uint8)
    out = []
    for i in order:
        r, c, a = rr[i], cc[i], rad[i]
        if covered[r, c] or a < cfg.min_crown_radius_m:
            continue
        cv2.circle(covered, (int(c), int(r)), max(1, int(round(cfg.crown_overlap * a / res))), 1, -1)
        near = np.argsort(np.abs(stats.radii - a))[: cfg.height_neighbours]
        top = float(stats.heights[rng.choice(near)]) * rng.uniform(0.92, 1.08)
        top = max(top, a / 0.45)  # the allometry tree_statistics bounds radii by (r <= 0.45 h)
        m = np.zeros((H, W), np.uint8)
        cv2.circle(m, (int(c), int(r)), max(1, int(round(0.7 * a / res))), 1, -1)
        col = np.median(rgb[m > 0], axis=0)
        out.append([(c + 0.5) * res, (H - r - 0.5) * res, a, top, *col])
    return np.asarray(out, np.float64).reshape(-1, 7)


def tree_objects(rng: np.random.Generator, crowns: np.ndarray, offset: float, height: np.ndarray,
                 height_res: float, light_gain: float) -> np.ndarray:
    """Renderer rows (N, 12) for crowns [x, y, a, top, r, g, b] (image metres; ``offset`` = pad)."""
    n = len(crowns)
    if n == 0:
        return np.zeros((0, 12), np.float32)
    xy = crowns[:, :2] + offset
    a, top = crowns[:, 2], crowns[:, 3]
    crown_b = np.clip(top * rng.uniform(0.25, 0.38, n), 1.0, 1.4 * a)  # no cypress-thin crowns
    trunk_h = np.clip(top - 2 * crown_b, 1.2, None)
    z = sample_bilinear(height, height_res, xy)
    # the photo's crown colour already holds the crown's own shade: brighten it back
    col = np.clip(crowns[:, 4:7] * CROWN_BRIGHTEN / light_gain, 0.02, 1.0)
    return np.column_stack([np.full(n, TREE), xy, z, a, crown_b, trunk_h, col,
                            0.12 + 0.012 * top, rng.uniform(0.3, 0.9, n)]).astype(np.float32)


def _fill_holes(rgb: np.ndarray, valid: np.ndarray, res: float) -> np.ndarray:
    """Invalid pixels get a wide blur of the valid ones (normalised convolution)."""
    if valid.all():
        return rgb
    sigma = max(3.0, 5.0 / res)
    small = max(1, int(sigma / 4))
    f = rgb.astype(np.float32)[::small, ::small] * valid[::small, ::small, None]
    w = valid[::small, ::small].astype(np.float32)
    s = sigma / small
    num = cv2.GaussianBlur(f, (0, 0), s)
    den = cv2.GaussianBlur(w, (0, 0), s)[..., None]
    fill = np.where(den > 1e-4, num / np.maximum(den, 1e-4), f[valid[::small, ::small]].mean(axis=0))
    fill = _resize(fill, rgb.shape[:2], cv2.INTER_LINEAR)
    return np.where(valid[..., None], rgb, np.clip(fill, 0, 255).astype(np.uint8))


def appearance_change(rng: np.random.Generator, rgb: np.ndarray, res: float, crowns: np.ndarray,
                      strength: float, cfg: RealConfig) -> tuple[np.ndarray, dict]:
    """The "other date" of a single-date orthophoto ``rgb`` (H, W, 3) uint8 at ``res``: a seasonal
    colour shift and white-balance change, blur (resolution loss), some crowns painted out
    (``crowns`` in image metres) and some crowns copied onto open ground (new objects), all
    scaled by ``strength`` 0..1. Returns the image and what was done."""
    H, W = rgb.shape[:2]
    out = rgb.copy()
    n = len(crowns)
    n_gone = int(round(cfg.gap_tree_removal * strength * n))
    n_new = int(round(cfg.gap_tree_added * strength * n))
    gone = rng.choice(n, n_gone, replace=False) if n_gone else np.zeros(0, int)
    mask = np.zeros((H, W), np.uint8)
    for i in gone:
        x, y, a = crowns[i, :3]
        cv2.circle(mask, (int(x / res), int(H - y / res)), int(np.ceil(1.15 * a / res)), 255, -1)
    if n_gone:
        out = cv2.inpaint(out, mask, 3, cv2.INPAINT_TELEA)
    for _ in range(n_new):
        i = int(rng.integers(n))
        x, y, a = crowns[i, :3]
        k = int(np.ceil(a / res))
        c0, r0 = int(x / res) - k, int(H - y / res) - k
        dst = (int(rng.integers(k, max(k + 1, W - k))), int(rng.integers(k, max(k + 1, H - k))))
        if c0 < 0 or r0 < 0 or c0 + 2 * k + 1 > W or r0 + 2 * k + 1 > H:
            continue
        patch = out[r0:r0 + 2 * k + 1, c0:c0 + 2 * k + 1].copy()
        pm = np.zeros(patch.shape[:2], np.uint8)
        cv2.circle(pm, (k, k), k, 255, -1)
        try:
            out = cv2.seamlessClone(patch, out, pm, dst, cv2.NORMAL_CLONE)
        except cv2.error:
            continue
    f = out.astype(np.float32) / 255.0
    f = season_shift(f, cfg.gap_season * strength)
    gain = 1.0 + rng.normal(0.0, cfg.gap_white_balance * strength, 3)
    gamma = float(np.exp(rng.normal(0.0, 0.15 * strength)))
    f = np.clip(f * gain, 0, 1) ** gamma
    sigma_px = cfg.gap_blur_m * strength / res
    if sigma_px > 0.3:
        f = cv2.GaussianBlur(f, (0, 0), sigma_px)
    img = (np.clip(f, 0, 1) * 255 + 0.5).astype(np.uint8)
    return img, {"strength": round(float(strength), 3), "trees_removed": int(n_gone), "trees_added": int(n_new),
                 "season_shift": round(cfg.gap_season * strength, 3), "white_balance_gain": [round(float(v), 3) for v in gain],
                 "gamma": round(gamma, 3), "blur_sigma_m": round(cfg.gap_blur_m * strength, 3)}


def _square(img: np.ndarray, res: float, pad_m: float) -> tuple[np.ndarray, int, float]:
    """Pad ``img`` (H, W, ...) by mirroring into a square of side max(H, W) + 2 pad: returns the
    square, the pad in pixels (west and south) and its side in metres."""
    H, W = img.shape[:2]
    p = int(np.ceil(pad_m / res))
    n = max(H, W) + 2 * p
    top, left = n - H - p, p  # the image's SW corner sits p pixels from the west and south edges
    out = cv2.copyMakeBorder(img, top, p, left, n - W - p, cv2.BORDER_REFLECT_101)
    return out, p, n * res


def build_real_world(cfg: SynthConfig, real: RealConfig, ground: PlaceImage, map_valid: np.ndarray,
                     stats: TreeStats, seed: int) -> tuple[RealWorld, np.ndarray]:
    """The world of one place seen on ``ground``'s date; ``map_valid`` (H, W) is the map date's
    valid mask on the same grid. Returns the world and its crowns (N, 7) in image metres."""
    rng = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
    valid = ground.valid & map_valid
    ores = ground.resolution
    H, W = ground.rgb.shape[:2]
    cres = max(ores, real.class_res)
    _, tree, water = vegetation(ground, cres, real)
    crgb = _at_res(ground.rgb, ores, cres).astype(np.float32) / 255.0
    crowns = place_trees(rng[0], tree, cres, stats, crgb, real)
    # albedo: the photo at its resolution (at most work_res fine)
    ares = max(ores, real.work_res)
    alb = _at_res(_fill_holes(ground.rgb, ground.valid, ores), ores, ares)
    Ha, Wa = alb.shape[:2]
    ares_y, ares_x = H * ores / Ha, W * ores / Wa  # keep the image's exact extent
    ares = 0.5 * (ares_x + ares_y)
    sun = sun_vector(real.sun_azimuth_deg, real.sun_elevation_deg)
    gain = real.ambient + float(sun[2])  # lit flat ground = ambient + Lambert
    shade = np.zeros((Ha, Wa), np.uint8)
    for x, y, a in crowns[:, :3]:
        cv2.circle(shade, (int(x / ares), int(Ha - y / ares)), max(1, int(round(0.9 * a / ares))), 255, -1)
    shade = cv2.GaussianBlur(shade.astype(np.float32) / 255.0, (0, 0), max(1.0, 0.5 / ares))[..., None]
    f = alb.astype(np.float32) / 255.0
    f = f * (1 - real.under_crown_mix * shade) + FOREST_FLOOR * real.under_crown_mix * shade
    alb = (np.clip(f / gain, 0, 1) * 255 + 0.5).astype(np.uint8)
    alb_sq, p, size = _square(alb, ares, real.pad_m)
    pad = p * ares
    e0, n0 = ground.top_left[0] - pad, ground.top_left[1] - H * ores - pad
    height = make_height(rng[1], size, real.height_res, real.relief)
    objects = tree_objects(rng[2], crowns, pad, height, real.height_res, gain)
    shadow = cast_shadow(objects, size, real.shadow_res, sun)
    world_cfg = replace(cfg.world, size=size, crs=ground.crs, crs_origin=(e0, n0), albedo_res=ares,
                        height_res=real.height_res, shadow_res=real.shadow_res)
    cfg = replace(cfg, world=world_cfg, seed=seed)
    # drivable cells on the world square
    nav = max(real.nav_res, size / real.max_nav_cells)
    nn = int(round(size / nav))
    nav = size / nn
    img_cells = np.zeros((nn, nn), np.uint8)
    ok = valid & ~_resize(water.astype(np.uint8), (H, W), cv2.INTER_NEAREST).astype(bool)
    ok_nav = _resize(ok.astype(np.uint8), (int(round(H * ores / nav)), int(round(W * ores / nav))), cv2.INTER_NEAREST)
    r0 = nn - int(round(pad / nav)) - ok_nav.shape[0]
    c0 = int(round(pad / nav))
    img_cells[r0:r0 + ok_nav.shape[0], c0:c0 + ok_nav.shape[1]] = ok_nav
    free = binary_erosion(img_cells > 0, structure=_disk(int(np.ceil(real.edge_margin_m / nav))))
    blocked = np.zeros((nn, nn), np.uint8)
    for o in objects:
        x, y, a, h, trunk_r = float(o[1]), float(o[2]), float(o[4]), float(o[6]), float(o[10])
        rad = max(0.75 * a, trunk_r + real.trunk_clearance_m) if h < real.low_crown_m else trunk_r + real.trunk_clearance_m
        cv2.circle(blocked, (int(x / nav), int(nn - y / nav)), int(np.ceil(rad / nav)), 1, -1)
    free &= blocked == 0
    world = RealWorld(cfg, real, height, alb_sq, ares, objects, sun, shadow, pad, (W * ores, H * ores), valid,
                      ores, tree, cres, free, nav)
    return world, crowns


def make_real_scene(world: RealWorld):
    """The Rust renderer (``bevloc._core.Scene``) of a real-orthophoto world."""
    r = world.real
    return _core.Scene(world.height, r.height_res, world.albedo, world.albedo_res, world.objects,
                       sky=SKY, sun_dir=world.sun.astype(np.float64), ambient=r.ambient,
                       shadow=world.shadow, shadow_res=r.shadow_res, ground_detail=r.ground_detail)
