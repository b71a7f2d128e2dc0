"""``bevloc demo`` and its procedural scene: the files, and that the BEV shows the scene."""

from __future__ import annotations

import cv2
import numpy as np

from bevloc import GridSpec, _core
from bevloc.cli import main
from bevloc.demo import bev_image, demo_poses
from bevloc.demo_scene import DEFAULT_OBJECTS, Box, Camera, Cylinder, render


def _frame_bev():
    cam, grid = Camera(), GridSpec()
    rgb, depth = render(cam)
    feats = np.ascontiguousarray(rgb.transpose(2, 0, 1), dtype=np.float32) / 255.0
    bev, occ = _core.lift_bev(feats, depth, cam.K(), cam.T_base_cam(), *grid.core_args(), 1, 0.0, 30.0)
    return cam, grid, rgb, depth, bev, occ


def test_demo_writes_the_pictures(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "2"]) == 0
    names = ["rgb.png", "depth.png", "bev.png", "temporal_stack.png"]
    printed = capsys.readouterr().out
    for name in names:
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 100 and img.shape[1] > 100, name
        assert name in printed
    assert cv2.imread(str(out / "rgb.png")).shape == (384, 512, 3)
    assert sorted(p.name for p in out.iterdir()) == sorted(names)  # no temporary files left


def test_bev_lies_in_front_of_the_robot_and_shows_the_boxes():
    _, grid, _, _, bev, occ = _frame_bev()
    (x0, y0, _), (vx, vy, _) = grid.origin, grid.voxel_size
    xc = x0 + (np.arange(grid.shape[0]) + 0.5) * vx
    yc = y0 + (np.arange(grid.shape[1]) + 0.5) * vy
    occupied_x = np.broadcast_to(xc[:, None], occ.shape)[occ]
    occupied_y = np.broadcast_to(yc[None, :], occ.shape)[occ]
    assert occ.sum() > 500
    assert occupied_x.min() > 1.0  # the ground under and behind the camera is not seen
    assert (np.abs(occupied_y) <= occupied_x + 1.0).all()  # inside the 90 degree field of view
    # the front faces of the red box (x = 6, y in [-3, -1]) and the blue box (x = 10, y in [3, 5])
    cell = lambda x, y: (int((x - x0) // vx), int((y - y0) // vy))  # noqa: E731
    r, g, b = bev[:, cell(6.0, -2.0)[0], cell(6.0, -2.0)[1]]
    assert r > 2 * g and r > 2 * b
    r, g, b = bev[:, cell(10.0, 4.0)[0], cell(10.0, 4.0)[1]]
    assert b > 2 * r and b > 1.5 * g
    # picture orientation: forward is up, left is left
    img = bev_image(bev, occ)
    assert img.shape == (*grid.bev_shape, 3)
    np.testing.assert_array_equal(img[0, 0], np.clip(bev[:, -1, -1], 0, 1) if occ[-1, -1] else 0.15)


def _on_surface(p: np.ndarray, obj: Box | Cylinder, tol: float = 1e-3) -> np.ndarray:
    if isinstance(obj, Box):
        lo, hi = np.asarray(obj.lo), np.asarray(obj.hi)
        inside = ((p >= lo - tol) & (p <= hi + tol)).all(1)
        face = (np.abs(p - lo) < tol) | (np.abs(p - hi) < tol)
        return inside & face.any(1)
    r = np.hypot(p[:, 0] - obj.x, p[:, 1] - obj.y)
    side = (np.abs(r - obj.radius) < tol) & (p[:, 2] > -tol) & (p[:, 2] < obj.height + tol)
    top = (np.abs(p[:, 2] - obj.height) < tol) & (r < obj.radius + tol)
    return side | top


def test_ray_caster_depth_lies_on_the_scene_surfaces():
    cam = Camera(width=128, height=96, focal=64.0)
    pose = (2.0, -0.5, 0.3)
    _, depth = render(cam, pose, dropout=0.05, seed=3)
    assert np.isnan(depth).mean() > 0.02 and np.isinf(depth).any()  # dropouts and sky
    pts, valid = _core.unproject(depth, cam.K())
    c, s = np.cos(pose[2]), np.sin(pose[2])
    T_world_base = np.array([[c, -s, 0, pose[0]], [s, c, 0, pose[1]], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    T = T_world_base @ cam.T_base_cam()
    p = pts[valid].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    tol = 2e-6 * np.linalg.norm(p - T[:3, 3], axis=1).max() + 1e-3  # float32 depth
    hit = np.abs(p[:, 2]) < tol
    for obj in DEFAULT_OBJECTS:
        hit |= _on_surface(p, obj, tol)
    assert hit.all()


def test_demo_poses_drive_straight_then_turn_left():
    poses = demo_poses(8)
    steps = np.diff(poses, axis=0)
    np.testing.assert_allclose(np.hypot(steps[:, 0], steps[:, 1]), 0.5)
    assert (steps[:3, 2] == 0).all() and (steps[3:, 2] > 0).all()
