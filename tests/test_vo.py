"""bevloc.vo: RGB-D visual odometry on frames rendered from a textured box scene with known motion."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from bevloc import errors
from bevloc.types import wrap_angle
from bevloc.vo import RgbdOdometry, VoConfig, se2_from_se3

W, H = 320, 240
K = np.array([[220.0, 0.0, (W - 1) / 2], [0.0, 220.0, (H - 1) / 2], [0.0, 0.0, 1.0]])


def base_T_cam(height: float = 1.0, pitch: float = math.radians(15)) -> np.ndarray:
    """Camera 1 m above the base, looking forward, pitched down (optical: x right, y down, z fwd)."""
    c, s = math.cos(pitch), math.sin(pitch)
    T = np.eye(4)
    T[:3, 0] = (0.0, -1.0, 0.0)  # x_cam = right = -y_base
    T[:3, 1] = (-s, 0.0, -c)  # y_cam = down, tilted back by the pitch
    T[:3, 2] = (c, 0.0, -s)  # z_cam = forward, tilted down
    T[:3, 3] = (0.0, 0.0, height)
    return T


def se2_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = (x, y)
    return T


def _texture(rng: np.random.Generator, n: int = 512) -> np.ndarray:
    """A blotchy random texture (float32 in [0, 255]) with corners at several scales."""
    tex = np.zeros((n, n), np.float32)
    for cells, weight in ((16, 0.5), (64, 0.35), (256, 0.15)):
        coarse = rng.uniform(0, 1, (cells, cells)).astype(np.float32)
        tex += weight * cv2.resize(coarse, (n, n), interpolation=cv2.INTER_CUBIC if cells < 256 else cv2.INTER_NEAREST)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return (255.0 * tex).astype(np.float32)


class BoxWorld:
    """A textured floor (z = 0) inside a 30 x 16 m room of 4 m walls, ray-cast in numpy.

    Each plane is (normal axis, offset, the two in-plane axes); texture coordinates are the two
    in-plane world coordinates at 4 cm per texel (wrapping).
    """

    PLANES = ((2, 0.0, (0, 1)), (0, 15.0, (1, 2)), (0, -15.0, (1, 2)), (1, 8.0, (0, 2)), (1, -8.0, (0, 2)))

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.textures = [_texture(rng) for _ in self.PLANES]

    def render(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 image and (H, W) float32 depth (z in the camera, m) seen from a pose."""
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
        rays = rays_cam @ T_world_cam[:3, :3].T
        origin = T_world_cam[:3, 3]
        best_t = np.full((H, W), np.inf)
        image = np.zeros((H, W), np.float32)
        for (axis, offset, (a, b)), tex in zip(self.PLANES, self.textures):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (offset - origin[axis]) / rays[..., axis]
            hit = origin + t[..., None] * rays
            inside = (t > 1e-6) & (np.abs(hit[..., 0]) <= 15.0 + 1e-6) & (np.abs(hit[..., 1]) <= 8.0 + 1e-6)
            inside &= (hit[..., 2] >= -1e-6) & (hit[..., 2] <= 4.0)
            closer = inside & (t < best_t)
            n = tex.shape[0]
            map_x = np.mod(hit[..., a] / 0.04, n).astype(np.float32)
            map_y = np.mod(hit[..., b] / 0.04, n).astype(np.float32)
            sampled = cv2.remap(tex, np.nan_to_num(map_x), np.nan_to_num(map_y), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            image = np.where(closer, sampled, image)
            best_t = np.where(closer, t, best_t)
        depth = np.where(np.isfinite(best_t), best_t, np.nan).astype(np.float32)  # ray z = 1: t is depth
        gray = np.clip(image, 0, 255).astype(np.uint8)
        return np.repeat(gray[..., None], 3, axis=2), depth


@pytest.fixture(scope="module")
def world() -> BoxWorld:
    return BoxWorld(seed=3)


def _frame(world: BoxWorld, pose: tuple[float, float, float], T_bc: np.ndarray):
    return world.render(se2_matrix(*pose) @ T_bc)


@pytest.mark.parametrize(
    "motion",
    [(0.4, 0.0, 0.0), (0.3, 0.05, math.radians(4)), (0.2, -0.1, math.radians(-6)), (-0.25, 0.0, 0.0)],
)
def test_single_step_motion_recovered(world, motion):
    T_bc = base_T_cam()
    start = (-6.0, 1.0, 0.3)
    end = tuple(se2_from_se3(se2_matrix(*start) @ se2_matrix(*motion)))
    vo = RgbdOdometry(K, T_bc)
    first = vo.step(0.0, *_frame(world, start, T_bc))
    assert first.reason == "first frame" and not first.fallback
    step = vo.step(0.1, *_frame(world, end, T_bc))
    assert not step.fallback, step.reason
    assert step.n_inliers >= 50
    np.testing.assert_allclose(step.increment[:2], motion[:2], atol=0.015)
    assert abs(wrap_angle(step.increment[2] - motion[2])) < math.radians(0.5)
    np.testing.assert_allclose(step.odom, step.increment, atol=1e-12)  # odom starts at the first base pose


def drive_arc(world: BoxWorld, n: int = 21, step=(0.3, 0.0, math.radians(2.0))):
    """Run the VO along an arc; return its steps and the true poses relative to the first one."""
    T_bc = base_T_cam()
    vo = RgbdOdometry(K, T_bc)
    start = se2_matrix(-10.0, -2.0, 0.2)
    pose, steps, truth = start, [], []
    for k in range(n):
        steps.append(vo.step(0.1 * k, *world.render(pose @ T_bc)))
        truth.append(se2_from_se3(np.linalg.inv(start) @ pose))
        pose = pose @ se2_matrix(*step)
    return steps, np.array(truth)


def test_zero_distortion_path_matches(world):
    """Given distortion coefficients (all zero here), the undistortion path gives the same motion."""
    T_bc = base_T_cam()
    a, b = _frame(world, (-6.0, 1.0, 0.3), T_bc), _frame(world, (-5.7, 1.1, 0.33), T_bc)
    plain, with_d = RgbdOdometry(K, T_bc), RgbdOdometry(K, T_bc, D=np.zeros(5))
    plain.step(0.0, *a)
    with_d.step(0.0, *a)
    np.testing.assert_allclose(with_d.step(0.1, *b).increment, plain.step(0.1, *b).increment, atol=1e-6)


def test_trajectory_drift_is_small(world):
    """An arc of 20 steps (6 m, 40 degrees): the accumulated odometry drifts under 1 % of the path."""
    steps, truth = drive_arc(world)
    assert not any(s.fallback for s in steps)
    odom = np.array([s.odom for s in steps])
    err = np.hypot(*(odom[:, :2] - truth[:, :2]).T)
    assert err[-1] < 0.01 * 6.0  # measured: 0.016 m (0.3 %), yaw 0.07 degrees
    assert np.max(np.abs(wrap_angle(odom[:, 2] - truth[:, 2]))) < math.radians(0.5)


def test_fallback_to_constant_velocity_when_featureless(world):
    T_bc = base_T_cam()
    vo = RgbdOdometry(K, T_bc)
    vo.step(0.0, *_frame(world, (0.0, 0.0, 0.0), T_bc))
    good = vo.step(0.1, *_frame(world, (0.3, 0.0, 0.0), T_bc))
    assert not good.fallback
    blank = np.full((H, W, 3), 128, np.uint8)
    depth = np.full((H, W), 5.0, np.float32)
    step = vo.step(0.3, blank, depth)  # a blank image, 0.2 s later
    assert step.fallback and step.reason.startswith("fallback")
    np.testing.assert_allclose(step.increment, good.increment * 2.0, atol=1e-12)  # same velocity, twice the time
    assert step.increment_covariance[0, 0] > 10 * good.increment_covariance[0, 0]
    assert vo.n_fallbacks == 1


def test_vo_feeds_the_fusion_graph(world):
    from bevloc.fusion import FusionConfig
    from bevloc.fusion.graph import FusionGraph
    from bevloc.fusion.initial import WorldFix

    T_bc = base_T_cam()
    vo = RgbdOdometry(K, T_bc)
    graph = FusionGraph(FusionConfig(gps_mode="first", initial_yaw=0.0))
    for k in range(4):
        s = vo.step(0.1 * k, *_frame(world, (0.25 * k, 0.0, 0.0), T_bc))
        fix = WorldFix(0.0, np.array([0.0, 0.0]), np.eye(2) * 1e-4) if k == 0 else None
        graph.add_frame(s.stamp, s.odom, gps=fix, increment_covariance=s.increment_covariance)
    est = graph.estimate()
    assert est.x == pytest.approx(0.75, abs=0.05) and abs(est.y) < 0.05


def test_bad_inputs():
    T_bc = base_T_cam()
    with pytest.raises(errors.ShapeError, match="K: expected shape"):
        RgbdOdometry(np.eye(2), T_bc)
    with pytest.raises(errors.InvalidValueError, match="T_base_cam: expected a rigid transform"):
        RgbdOdometry(K, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(errors.ConfigError, match="corner_quality"):
        VoConfig(corner_quality=1.5)
    vo = RgbdOdometry(K, T_bc)
    with pytest.raises(errors.ShapeError, match="rgb: expected shape"):
        vo.step(0.0, np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32))
    with pytest.raises(errors.DtypeError, match="rgb: expected uint8"):
        vo.step(0.0, np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32))
    with pytest.raises(errors.ShapeError, match="depth: expected shape"):
        vo.step(0.0, np.zeros((H, W, 3), np.uint8), np.zeros((H, W + 1), np.float32))
    with pytest.raises(errors.DtypeError, match="depth: expected float32"):
        vo.step(0.0, np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16))
    vo.step(1.0, np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.float32))
    with pytest.raises(errors.InvalidValueError, match="stamp"):
        vo.step(0.5, np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.float32))


def test_fallback_when_the_previous_depth_is_invalid(world):
    T_bc = base_T_cam()
    vo = RgbdOdometry(K, T_bc)
    img, _ = _frame(world, (0.0, 0.0, 0.0), T_bc)
    vo.step(0.0, img, np.full((H, W), np.nan, np.float32))  # no usable depth at all
    step = vo.step(0.1, *_frame(world, (0.3, 0.0, 0.0), T_bc))
    assert step.fallback and "corners with depth" in step.reason
    np.testing.assert_allclose(step.increment, 0.0)  # no velocity known yet: standing still
    assert np.all(np.diag(step.increment_covariance) > 0)
