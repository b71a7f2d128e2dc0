"""Cast shadows of canopies and buildings on the ground, for one sun direction (numpy).

Objects are rasterised into occluder slabs (bottom and top height above the terrain and an
extinction coefficient per metre); each ground pixel then marches towards the sun and loses
direct light exponentially with the path length inside occluders (crowns are semi-transparent,
buildings opaque). Output: the renderer's ``shadow`` raster, 0..1 multiplier of direct sun.
"""

from __future__ import annotations

import numpy as np

from .objects import BUILDING, TREE

__all__ = ["sun_vector", "occluders", "cast_shadow"]

CANOPY_EXTINCTION = 0.35  #: 1/m: a 6 m thick crown lets ~12 % of the direct sun through
SOLID_EXTINCTION = 50.0  #: 1/m: buildings and rocks


def sun_vector(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector pointing TO the sun in world ENU; azimuth clockwise from north."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


def occluders(objects: np.ndarray, size: float, res: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bottom, top, extinction) float32 (n, n) rasters above the local ground (terrain convention,
    row 0 = north). Pixels without an occluder have top = 0."""
    n = max(2, int(round(size / res)))
    bot = np.full((n, n), np.inf, np.float32)
    top = np.zeros((n, n), np.float32)
    ext = np.zeros((n, n), np.float32)
    for o in objects:
        kind, x, y, _, a, b, h = o[:7]
        if kind == BUILDING:
            reach = float(np.hypot(a, b))
        else:
            reach = float(a)
        c0, c1 = int((x - reach) / res), int(np.ceil((x + reach) / res))
        r0, r1 = int(n - (y + reach) / res), int(np.ceil(n - (y - reach) / res))
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, n), min(r1, n)
        if c0 >= c1 or r0 >= r1:
            continue
        cx = (np.arange(c0, c1) + 0.5) * res - x
        cy = (n - np.arange(r0, r1) - 0.5) * res - y
        dx, dy = np.meshgrid(cx, cy)
        if kind == BUILDING:
            cs, sn = np.cos(o[10]), np.sin(o[10])
            inside = (np.abs(cs * dx + sn * dy) <= a) & (np.abs(-sn * dx + cs * dy) <= b)
            lo, hi, e = np.zeros_like(dx), np.full_like(dx, h), SOLID_EXTINCTION
        else:
            q = 1.0 - (dx * dx + dy * dy) / (a * a)
            inside = q > 0
            half = b * np.sqrt(np.clip(q, 0, 1))
            centre = h + b if kind == TREE else b * o[10]
            lo, hi = centre - half, centre + half
            e = CANOPY_EXTINCTION if kind == TREE or o[10] > 0.7 else SOLID_EXTINCTION
        sl = (slice(r0, r1), slice(c0, c1))
        bot[sl] = np.where(inside, np.minimum(bot[sl], lo), bot[sl])
        top[sl] = np.where(inside, np.maximum(top[sl], hi), top[sl])
        ext[sl] = np.where(inside, np.maximum(ext[sl], e), ext[sl])
    bot[~np.isfinite(bot)] = 0.0
    return bot, top, ext


def _shift(a: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """out[r, c] = a[r + dr, c + dc] (zero outside)."""
    out = np.zeros_like(a)
    h, w = a.shape
    rs, re = max(0, -dr), min(h, h - dr)
    cs, ce = max(0, -dc), min(w, w - dc)
    if rs < re and cs < ce:
        out[rs:re, cs:ce] = a[rs + dr:re + dr, cs + dc:ce + dc]
    return out


def cast_shadow(objects: np.ndarray, size: float, res: float, sun: np.ndarray) -> np.ndarray:
    """Direct-sun multiplier on the ground, float32 (n, n) in 0..1 (1 = fully lit)."""
    bot, top, ext = occluders(objects, size, res)
    sun = np.asarray(sun, np.float64)
    horiz = float(np.hypot(sun[0], sun[1]))
    n = top.shape[0]
    if horiz < 1e-6 or not np.any(top > 0):
        return np.ones((n, n), np.float32)
    tan_el = sun[2] / horiz
    de, dn = sun[0] / horiz, sun[1] / horiz
    depth = np.zeros((n, n), np.float32)  # optical depth
    step = res  # horizontal march step, m
    seg = step * float(np.sqrt(1.0 + tan_el * tan_el))  # 3-D path per step
    max_h = float(top.max())
    k = 1
    while k * step * tan_el <= max_h:
        d = k * step
        dr, dc = int(round(-dn * d / res)), int(round(de * d / res))
        zr = d * tan_el
        b, t, e = _shift(bot, dr, dc), _shift(top, dr, dc), _shift(ext, dr, dc)
        hit = (t > 0) & (b <= zr) & (zr <= t)
        depth += np.where(hit, e * seg, 0.0).astype(np.float32)
        k += 1
    return np.exp(-depth).astype(np.float32)
