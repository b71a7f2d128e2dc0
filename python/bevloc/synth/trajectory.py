"""The robot's ground-truth drive along the trail network.

A route is a random walk over the junction graph (preferring to go straight, avoiding edges it
has already driven, never leaving the allowed edges of its split). The route is smoothed like a
driver cuts corners, given a slowly varying lateral offset on the trail, and a speed profile: a
cruise speed wandering between ``speed_min`` and ``speed_max``, capped in turns by the lateral
acceleration limit and ramped by the longitudinal one (forward-backward passes). Poses are
sampled at ``sim_rate``; roll and pitch follow the terrain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..errors import ConfigError
from .config import DriveConfig
from .terrain import sample_bilinear
from .trails import TrailNetwork

__all__ = ["Trajectory", "plan_route", "drive", "rotation_zyx"]


@dataclass(frozen=True)
class Trajectory:
    """Ground truth of base_link in the world (local ENU, m), sampled at ``DriveConfig.sim_rate``."""

    t: np.ndarray  #: (T,) seconds from the start
    xy: np.ndarray  #: (T, 2) position, m
    z: np.ndarray  #: (T,) height of base_link (on the ground), m
    yaw: np.ndarray  #: (T,) heading, rad, CCW from east (unwrapped)
    pitch: np.ndarray  #: (T,) rad, positive = nose down (rotation about +y of FLU)
    roll: np.ndarray  #: (T,) rad, positive = left side up (rotation about +x)
    speed: np.ndarray  #: (T,) forward speed, m/s

    def __len__(self) -> int:
        return len(self.t)

    def matrices(self, idx: np.ndarray | None = None) -> np.ndarray:
        """T_world_base (K, 4, 4) float64 at sample indices ``idx`` (all when None)."""
        i = np.arange(len(self.t)) if idx is None else np.asarray(idx)
        T = np.tile(np.eye(4), (len(i), 1, 1))
        T[:, :3, :3] = rotation_zyx(self.yaw[i], self.pitch[i], self.roll[i])
        T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = self.xy[i, 0], self.xy[i, 1], self.z[i]
        return T


def rotation_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), (K, 3, 3)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    R = np.empty((len(np.atleast_1d(yaw)), 3, 3))
    R[:, 0] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1)
    R[:, 1] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1)
    R[:, 2] = np.stack([-sp, cp * sr, cp * cr], -1)
    return R


def plan_route(rng: np.random.Generator, net: TrailNetwork, length: float,
               allowed: np.ndarray | None = None, start: int | None = None) -> np.ndarray:
    """A (M, 2) polyline of at least ``length`` metres (or as long as the allowed component
    permits, driving back along dead ends) over the edges where ``allowed`` (E,) is True."""
    ok = np.ones(len(net.edges), bool) if allowed is None else np.asarray(allowed, bool)
    if not ok.any():
        raise ConfigError("plan_route: no allowed trail edge")
    adj: dict[int, list[tuple[int, int]]] = {}
    for e, (a, b) in enumerate(net.edges):
        if ok[e]:
            adj.setdefault(int(a), []).append((e, int(b)))
            adj.setdefault(int(b), []).append((e, int(a)))
    nodes = sorted(adj)
    node = int(rng.choice(nodes)) if start is None or start not in adj else start
    pts = [net.nodes[node][None]]
    used = np.zeros(len(net.edges), int)
    prev_e, heading, total = -1, None, 0.0
    while total < length:
        opts = [(e, v) for e, v in adj[node] if e != prev_e] or adj[node]
        w = []
        for e, v in opts:
            p = net.oriented(e, node)
            d = p[min(5, len(p) - 1)] - p[0]
            turn = 0.0 if heading is None else np.angle(np.exp(1j * (np.arctan2(d[1], d[0]) - heading)))
            w.append(np.exp(-0.5 * (turn / 0.9) ** 2) * 0.25 ** used[e] + 1e-6)
        w = np.asarray(w) / np.sum(w)
        e, v = opts[int(rng.choice(len(opts), p=w))]
        p = net.oriented(e, node)
        pts.append(p[1:])
        total += float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
        d = p[-1] - p[max(0, len(p) - 6)]
        heading = float(np.arctan2(d[1], d[0]))
        used[e] += 1
        prev_e, node = e, v
    return np.concatenate(pts)


def _resample(poly: np.ndarray, ds: float) -> np.ndarray:
    seg = np.hypot(*np.diff(poly, axis=0).T)
    keep = np.r_[True, seg > 1e-6]
    poly = poly[keep]
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poly, axis=0).T))]
    q = np.arange(0.0, s[-1], ds)
    return np.stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])], 1)


def drive(rng: np.random.Generator, route: np.ndarray, cfg: DriveConfig, duration: float | None,
          height: np.ndarray, height_res: float, smooth_m: float = 8.0) -> Trajectory:
    """Drive ``route`` for ``duration`` seconds (raises ConfigError when the route is too short);
    ``duration=None`` drives the whole route (to its last full sample). ``smooth_m``: the
    Gaussian smoothing of the route (how much the driver cuts corners), m."""
    ds = 0.25
    p = _resample(route, ds)
    if len(p) < 40:
        raise ConfigError(f"drive: route too short ({len(p) * ds:.0f} m)")
    p = np.stack([gaussian_filter1d(p[:, k], smooth_m / ds, mode="nearest") for k in range(2)], 1)
    p = _resample(p, ds)
    tang = np.gradient(p, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tang[:, 1], tang[:, 0]], 1)
    wander = gaussian_filter1d(rng.standard_normal(len(p)), 15.0 / ds, mode="nearest")
    wander *= cfg.lane_offset_std / max(float(wander.std()), 1e-9)
    p = p + wander[:, None] * normal
    theta = np.unwrap(np.arctan2(*np.gradient(p, axis=0)[:, ::-1].T))
    kappa = gaussian_filter1d(np.gradient(theta) / ds, 2.0 / ds, mode="nearest")
    cruise = gaussian_filter1d(rng.standard_normal(len(p)), 60.0 / ds, mode="nearest")
    cruise = (cruise - cruise.min()) / max(float(np.ptp(cruise)), 1e-9)
    v = cfg.speed_min + (cfg.speed_max - cfg.speed_min) * cruise
    v = np.clip(np.minimum(v, np.sqrt(cfg.lateral_accel / np.maximum(np.abs(kappa), 1e-6))),
                cfg.speed_min * 0.5, cfg.speed_max)
    v[0] = cfg.speed_min
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * cfg.accel * ds))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * cfg.accel * ds))
    t_s = np.r_[0.0, np.cumsum(2 * ds / (v[1:] + v[:-1]))]
    if duration is None:
        duration = np.floor(t_s[-1] * cfg.sim_rate) / cfg.sim_rate
    if t_s[-1] < duration:
        raise ConfigError(f"drive: route lasts {t_s[-1]:.0f} s < {duration:.0f} s")
    t = np.arange(int(round(duration * cfg.sim_rate)) + 1) / cfg.sim_rate
    s_idx = np.interp(t, t_s, np.arange(len(p)))
    xy = np.stack([np.interp(s_idx, np.arange(len(p)), p[:, k]) for k in range(2)], 1)
    yaw = np.interp(s_idx, np.arange(len(p)), theta)
    speed = np.interp(s_idx, np.arange(len(p)), v)
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], 1)
    h = lambda q: sample_bilinear(height, height_res, q)  # noqa: E731
    z = h(xy)
    pitch = -np.arctan((h(xy + 0.9 * fwd) - h(xy - 0.9 * fwd)) / 1.8)
    roll = np.arctan((h(xy + 0.6 * left) - h(xy - 0.6 * left)) / 1.2)
    return Trajectory(t, xy, z, yaw, pitch, roll, speed)
