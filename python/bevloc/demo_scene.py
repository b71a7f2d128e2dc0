"""A procedural RGB-D frame for the demo and the benchmark: a forward camera above a textured ground
plane with a few coloured boxes and cylinders, ray-cast analytically in numpy.

Frames: the scene is defined in a world frame (ENU-like, z up, ground at z = 0); the robot base
(FLU) is at the SE(2) pose ``[x, y, yaw]`` in it; the camera (optical: x right, y down, z forward)
is mounted with ``T_base_cam``. Depth is the optical z of the first hit in metres (``inf`` for
sky, NaN for simulated sensor dropouts), RGB is uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Camera", "Box", "Cylinder", "DEFAULT_OBJECTS", "render"]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera on the robot."""

    width: int = 512  #: image width, px
    height: int = 384  #: image height, px
    focal: float = 256.0  #: fx = fy, px (90 degree horizontal field of view at 512 px)
    mount_height: float = 1.5  #: height of the optical centre above the base (ground), m
    pitch_deg: float = 10.0  #: downward tilt of the optical axis, degrees

    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsics, principal point at the image centre (pixel centres at integers)."""
        return np.array([[self.focal, 0.0, (self.width - 1) / 2], [0.0, self.focal, (self.height - 1) / 2], [0, 0, 1.0]])

    def T_base_cam(self) -> np.ndarray:
        """(4, 4) float64 camera optical frame -> base (FLU)."""
        t = math.radians(self.pitch_deg)
        pitch = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
        T = np.eye(4)
        T[:3, :3] = pitch @ np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])
        T[2, 3] = self.mount_height
        return T


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world frame."""

    lo: tuple[float, float, float]  #: min corner, m
    hi: tuple[float, float, float]  #: max corner, m
    rgb: tuple[float, float, float]  #: albedo in [0, 1]


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on the ground."""

    x: float  #: centre, m
    y: float  #: centre, m
    radius: float  #: m
    height: float  #: m
    rgb: tuple[float, float, float]  #: albedo in [0, 1]


#: the demo's scene, seen from the origin facing +x: red box ahead right, blue box left, ...
DEFAULT_OBJECTS: tuple[Box | Cylinder, ...] = (
    Box((6.0, -3.0, 0.0), (8.0, -1.0, 1.5), (0.85, 0.15, 0.1)),
    Box((10.0, 3.0, 0.0), (11.5, 5.0, 2.5), (0.15, 0.3, 0.9)),
    Box((15.0, -1.0, 0.0), (15.6, 2.0, 1.0), (0.9, 0.9, 0.9)),
    Cylinder(5.0, 3.0, 0.6, 2.0, (0.1, 0.75, 0.2)),
    Cylinder(12.0, -5.0, 0.8, 1.0, (0.95, 0.8, 0.1)),
)

_SUN = np.array([0.4, 0.3, 0.87]) / np.linalg.norm([0.4, 0.3, 0.87])
_SKY = np.array([0.55, 0.7, 0.95])


def _hit_box(o: np.ndarray, d: np.ndarray, b: Box) -> tuple[np.ndarray, np.ndarray]:
    """Slab test: distance along d (inf = miss) and outward normal per ray."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(d == 0, 1e-30, d)
        t1, t2 = (np.asarray(b.lo) - o) * inv, (np.asarray(b.hi) - o) * inv
    tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
    tmin, tmax = tn.max(axis=1), tf.min(axis=1)
    hit = (tmax >= tmin) & (tmin > 1e-6)
    axis = tn.argmax(axis=1)
    n = np.zeros_like(d)
    n[np.arange(len(d)), axis] = -np.sign(d[np.arange(len(d)), axis])
    return np.where(hit, tmin, np.inf), n


def _hit_cylinder(o: np.ndarray, d: np.ndarray, c: Cylinder) -> tuple[np.ndarray, np.ndarray]:
    oc = o[:, :2] - (c.x, c.y)
    a = (d[:, :2] ** 2).sum(1)
    b = 2 * (d[:, :2] * oc).sum(1)
    disc = b * b - 4 * a * ((oc**2).sum(1) - c.radius**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(disc)) / (2 * a)
        z = o[:, 2] + t_side * d[:, 2]
        t_side = np.where((disc >= 0) & (t_side > 1e-6) & (z >= 0) & (z <= c.height), t_side, np.inf)
        t_top = (c.height - o[:, 2]) / d[:, 2]
        p = oc + t_top[:, None] * d[:, :2]
        t_top = np.where((t_top > 1e-6) & ((p**2).sum(1) <= c.radius**2), t_top, np.inf)
    side = t_side <= t_top
    n = np.zeros_like(d)
    q = oc + np.where(side, t_side, 0)[:, None] * d[:, :2]
    n[:, :2] = np.where(side[:, None], q / c.radius, 0.0)
    n[:, 2] = np.where(side, 0.0, 1.0)
    return np.minimum(t_side, t_top), n


def _ground_albedo(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Grass with 2 m tiles and a fine pattern, and a dirt road along the world x axis (|y| < 1.2)."""
    checker = ((np.floor(x / 2) + np.floor(y / 2)) % 2) * 0.08
    fine = 0.04 * np.sin(3.1 * x) * np.sin(2.3 * y)
    grass = np.stack([0.3 + checker + fine, 0.5 + checker + fine, 0.2 + fine], axis=-1)
    road = np.array([0.55, 0.45, 0.3]) + fine[:, None]
    return np.where((np.abs(y) < 1.2)[:, None], road, grass)


def render(
    camera: Camera = Camera(),
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    objects: tuple[Box | Cylinder, ...] = DEFAULT_OBJECTS,
    dropout: float = 0.01,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the scene from the robot at ``pose`` = T_world_base as [x, y, yaw].

    Returns rgb uint8 (H, W, 3) and depth float32 (H, W) in metres (optical z; inf = sky,
    NaN = a simulated dropout on ``dropout`` of the pixels)."""
    h, w = camera.height, camera.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays_cam = np.stack([u.ravel(), v.ravel(), np.ones(h * w)], axis=1) @ np.linalg.inv(camera.K()).T  # z = 1
    x, y, yaw = pose
    T_world_base = np.array([[math.cos(yaw), -math.sin(yaw), 0, x], [math.sin(yaw), math.cos(yaw), 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    T_world_cam = T_world_base @ camera.T_base_cam()
    d = rays_cam @ T_world_cam[:3, :3].T
    o = np.broadcast_to(T_world_cam[:3, 3], d.shape)

    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
    t_best, normal = t_ground, np.tile([0.0, 0.0, 1.0], (len(d), 1))
    p = o + np.where(np.isfinite(t_ground), t_ground, 0)[:, None] * d
    albedo = _ground_albedo(p[:, 0], p[:, 1])
    for obj in objects:
        t, n = _hit_box(o, d, obj) if isinstance(obj, Box) else _hit_cylinder(o, d, obj)
        closer = t < t_best
        t_best = np.where(closer, t, t_best)
        normal[closer] = n[closer]
        albedo[closer] = obj.rgb

    shade = 0.45 + 0.55 * np.clip(normal @ _SUN, 0.0, 1.0)
    rgb = np.where(np.isfinite(t_best)[:, None], albedo * shade[:, None], _SKY)
    depth = t_best.astype(np.float32)  # the camera ray has optical z = 1, so t is the depth
    drop = np.random.default_rng(seed).random(h * w) < dropout
    depth[drop] = np.nan
    rgb8 = np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)
    return rgb8.reshape(h, w, 3), depth.reshape(h, w)
