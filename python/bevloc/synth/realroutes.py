"""Routes over the drivable ground of a real-orthophoto world, and their checks.

The drivable cells (``RealWorld.free``) shrunk by ``RealConfig.route_clearance_m`` form an
8-connected grid graph whose edge cost grows near obstacles (1 + 3 exp(-clearance / 1.5 m)).
A route starts at a random cell of the largest connected part and chains least-cost paths to
waypoints 15-45 m away (turning less than ~110 degrees, preferring cells not yet driven) until it
is long enough; ``trajectory.drive`` then gives it the speed profile and sensor-rate poses. A
drive is kept only when every pose is on a drivable cell and clear of every trunk
(``check_drive``); otherwise the route is drawn again.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion, distance_transform_edt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..errors import ConfigError
from .config import DriveConfig
from .realworld import RealWorld, _disk
from .trajectory import Trajectory, drive

__all__ = ["ROBOT_HALF_WIDTH", "check_drive", "plan_real_trajectory", "plan_fitting_trajectory"]

ROBOT_HALF_WIDTH = 0.6  #: m: a pose closer than this to a trunk's surface passes through it


def _graph(ok: np.ndarray, cost: np.ndarray, res: float):
    n = ok.shape[0]
    idx = np.full(ok.shape, -1, np.int64)
    idx[ok] = np.arange(int(ok.sum()))
    rows, cols, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = 0, n - dr
        c0, c1 = max(0, -dc), n - max(0, dc)
        a = ok[r0:r1, c0:c1] & ok[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        ia = idx[r0:r1, c0:c1][a]
        ib = idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc][a]
        step = res * np.hypot(dr, dc)
        wa = 0.5 * (cost[r0:r1, c0:c1][a] + cost[r0 + dr:r1 + dr, c0 + dc:c1 + dc][a]) * step
        rows += [ia, ib]
        cols += [ib, ia]
        w += [wa, wa]
    m = int(ok.sum())
    g = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m)).tocsr()
    rc = np.argwhere(ok)
    return g, rc


def _cell_xy(rc: np.ndarray, n: int, res: float) -> np.ndarray:
    return np.stack([(rc[:, 1] + 0.5) * res, (n - rc[:, 0] - 0.5) * res], axis=1)


def check_drive(world: RealWorld, xy: np.ndarray) -> tuple[bool, str]:
    """(ok, why not): every position (N, 2) lies on a drivable cell and at least
    ``ROBOT_HALF_WIDTH`` from every trunk surface."""
    n, res = world.free.shape[0], world.nav_res
    r = np.clip((n - xy[:, 1] / res).astype(int), 0, n - 1)
    c = np.clip((xy[:, 0] / res).astype(int), 0, n - 1)
    on = world.free[r, c]
    if not on.all():
        return False, f"{int((~on).sum())} poses off the drivable cells"
    t = world.trunks()
    if len(t):
        d, i = cKDTree(t[:, :2]).query(xy, k=1)
        if np.any(d - t[i, 2] < ROBOT_HALF_WIDTH):
            return False, "passes through a trunk"
    return True, ""


def _route(rng: np.random.Generator, g, rc: np.ndarray, comp: np.ndarray, xy: np.ndarray, clear: np.ndarray,
           length: float) -> np.ndarray:
    members = np.flatnonzero(comp)
    w = np.minimum(clear[members], 4.0) ** 2 + 1e-3
    cur = int(rng.choice(members, p=w / w.sum()))
    pts = [xy[cur][None]]
    visited = np.zeros(len(rc), bool)
    heading = None
    total = 0.0
    tree = cKDTree(xy)
    for _ in range(40):
        if total >= length:
            break
        dist, pred = dijkstra(g, indices=cur, return_predecessors=True, limit=400.0)
        d = np.hypot(*(xy - xy[cur]).T)
        cand = np.flatnonzero(np.isfinite(dist) & (d > 15.0) & (d < 45.0))
        if heading is not None and len(cand):
            ang = np.arctan2(xy[cand, 1] - xy[cur, 1], xy[cand, 0] - xy[cur, 0])
            turn = np.abs(np.angle(np.exp(1j * (ang - heading))))
            cand = cand[turn < np.deg2rad(110)]
        if not len(cand):
            break
        novelty = np.where(visited[cand], 0.05, 1.0)
        p = novelty * (np.minimum(clear[cand], 4.0) + 0.5)
        nxt = int(rng.choice(cand, p=p / p.sum()))
        path = [nxt]
        while path[-1] != cur:
            path.append(int(pred[path[-1]]))
        path = path[::-1]
        seg = xy[path]
        for q in tree.query_ball_point(seg, 3.0):
            visited[q] = True
        total += float(np.sum(np.hypot(*np.diff(seg, axis=0).T)))
        pts.append(seg[1:])
        heading = float(np.arctan2(*(seg[-1] - seg[max(0, len(seg) - 8)])[::-1]))
        cur = nxt
    return np.concatenate(pts)


def _truncate(tr: Trajectory, k: int) -> Trajectory:
    return Trajectory(tr.t[:k], tr.xy[:k], tr.z[:k], tr.yaw[:k], tr.pitch[:k], tr.roll[:k], tr.speed[:k])


def plan_real_trajectory(rng: np.random.Generator, world: RealWorld, frames: int, d: DriveConfig,
                         attempts: int = 25) -> Trajectory:
    """A drive of ``frames`` images at ``d.camera_rate`` over the drivable ground (module doc)."""
    real = world.real
    n, res = world.free.shape[0], world.nav_res
    ok = binary_erosion(world.free, structure=_disk(int(np.ceil(real.route_clearance_m / res))))
    if ok.sum() < 50:
        raise ConfigError(f"no drivable ground left in this place ({int(world.free.sum())} drivable cells)")
    clear = distance_transform_edt(world.free) * res
    cost = 1.0 + 3.0 * np.exp(-clear / 1.5)
    g, rc = _graph(ok, cost, res)
    _, lab = connected_components(g, directed=False)
    comp = lab == np.bincount(lab).argmax()
    xy = _cell_xy(rc, n, res)
    cl = clear[rc[:, 0], rc[:, 1]]
    ratio = int(round(d.sim_rate / d.camera_rate))
    need = (frames - 1) * ratio + 1
    duration = (frames - 1) / d.camera_rate
    length = duration * d.speed_max * 1.1 + 15.0
    why = "no route"
    reasons = []
    for _ in range(attempts):
        route = _route(rng, g, rc, comp, xy, cl, length)
        if len(route) < 2 or np.sum(np.hypot(*np.diff(route, axis=0).T)) < 12.0:
            why = "the drivable ground is too small for a route"
            continue
        try:
            tr = drive(rng, route, d, None, world.height, real.height_res, smooth_m=real.route_smoothing_m)
        except ConfigError as e:
            why = str(e)
            continue
        if len(tr) < need:
            why = f"route lasts {tr.t[-1]:.1f} s < {duration:.1f} s"
            length *= 1.25
            continue
        tr = _truncate(tr, need)
        good, why = check_drive(world, tr.xy)
        if good:
            return tr
        reasons.append(why)
    raise ConfigError(f"could not plan a {frames}-frame drive in {attempts} attempts (last: {why}; rejected drives: {reasons[:5]})")


def plan_fitting_trajectory(rng: np.random.Generator, world: RealWorld, frames: int, d: DriveConfig) -> Trajectory:
    """``plan_real_trajectory`` for ``frames`` images, or, in a place too cramped for that drive,
    the longest of 3/4, 9/16, ... of it down to ``RealConfig.frames_min`` images."""
    n = frames
    while True:
        try:
            return plan_real_trajectory(rng, world, n, d, attempts=25 if n == frames else 10)
        except ConfigError:
            if n <= world.real.frames_min:
                raise
            n = max(world.real.frames_min, int(n * 0.75))
