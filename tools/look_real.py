"""Look at real-orthophoto worlds: for each place, one PNG with the map (the other date) and the
ground photo with the tree crowns, drivable cells and a planned drive drawn on them, and three
camera frames along the drive next to the map crop around the robot at that moment (map-aligned,
north up, robot heading drawn).

    python tools/look_real.py out/look PLACE_SOURCE [PLACE_SOURCE ...] [--frames 200]
    python tools/look_real.py out/look --data data/real PLACE [PLACE ...]

PLACE_SOURCE as for ``bevloc synth --orthophotos`` (a folder, a GeoTIFF, ``IMAGE.jpg:RES``);
with ``--data`` the PLACEs of a generated set are read back instead (the bag's camera frames,
its ground truth and ``map.tif``: exactly what training and localization see).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from bevloc.synth.config import RealConfig, preset
from bevloc.synth.objects import tree_statistics
from bevloc.synth.ortho import discover_places, read_image
from bevloc.synth.realpipeline import map_image
from bevloc.synth.realroutes import plan_fitting_trajectory
from bevloc.synth.realworld import appearance_change, build_real_world, make_real_scene
from bevloc.synth.sensors import T_base_cam, s21_intrinsics


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _fit(img: np.ndarray, h: int) -> np.ndarray:
    return cv2.resize(img, (int(round(img.shape[1] * h / img.shape[0])), h), interpolation=cv2.INTER_AREA)


def _crop(mrgb: np.ndarray, uv: np.ndarray, yaw: float, res: float, half_m: float = 30.0) -> np.ndarray:
    half = int(half_m / res)
    pad = cv2.copyMakeBorder(mrgb, half, half, half, half, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    cx, cy = int(round(uv[0])) + half, int(round(uv[1])) + half
    crop = pad[cy - half:cy + half, cx - half:cx + half].copy()
    tip = (int(half + 12 / res * np.cos(yaw)), int(half - 12 / res * np.sin(yaw)))
    cv2.arrowedLine(crop, (half, half), tip, (255, 0, 255), 2, tipLength=0.3)
    return crop


def look_generated(root: Path, place: str, out_dir: Path) -> Path:
    """The PNG of one place of a generated set (module docstring)."""
    import json

    from bevloc.data import read_tum
    from bevloc.io import BagReader
    from bevloc.maps import load_map

    pdir = root / "places" / place
    pdoc = json.loads((pdir / "splits.json").read_text())
    info, w = pdoc["place_info"], pdoc["world"]
    name = next(iter(w["trajectories"]))
    t = w["trajectories"][name]
    m = load_map(pdir / "map.tif")
    mrgb = np.ascontiguousarray(np.asarray(m.image)[:, :, :3])
    _, gt = read_tum(pdir / t["gt"])
    uv = m.world_to_pixel(gt[:, :2])
    ov = mrgb.copy()
    cv2.polylines(ov, [np.round(uv).astype(np.int32).reshape(-1, 1, 2)], False, (255, 0, 255), 2)
    gap = info["map"]["domain_gap"]
    txt = (f"map {gap['map_date']} / ground {gap['ground_date']}" if gap["kind"] == "cross_date"
           else f"map: photo + change {gap['strength']}")
    rows = [_label(_fit(ov, 384), f"{place} ({info['split']}): {txt}, drive {t['length_m']} m")]
    with BagReader(pdir / t["bag"]) as r:
        frames = [f.rgb for f in r]
    picks = np.linspace(0, len(frames) - 1, 3).astype(int)
    for k in picks:
        rows.append(np.concatenate([_label(np.ascontiguousarray(frames[k]), f"camera frame {k}"),
                                    _fit(_label(_crop(mrgb, uv[k], gt[k, 2], m.resolution), "map crop 60 m, north up"), frames[k].shape[0])], 1))
    wd = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, wd - r.shape[1]), (0, 0))) for r in rows]
    out = out_dir / f"gen_{place}.png"
    cv2.imwrite(str(out), np.concatenate(rows, 0)[:, :, ::-1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("sources", nargs="+")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", type=Path, help="a generated real-orthophoto set: SOURCES are its place names")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.data is not None:
        for name in args.sources:
            print(look_generated(args.data, name, args.out))
        return
    cfg, real = preset("standard"), RealConfig()
    stats = tree_statistics()
    cam = cfg.camera
    K, Tbc = s21_intrinsics(cam.width, cam.height), T_base_cam(cam)
    for place in discover_places(args.sources):
        dates = sorted(place.dates)
        ground = read_image(place.dates[dates[0]], place.resolution)
        mimg = read_image(place.dates[dates[-1]], place.resolution) if len(dates) > 1 else None
        world, crowns = build_real_world(cfg, real, ground, (mimg or ground).valid, stats, args.seed)
        if mimg is not None:
            mrgb, _ = map_image(mimg, real.map_resolution)
            gap = f"map {dates[-1]}, ground {dates[0]}"
        else:
            base, _ = map_image(ground, real.map_resolution)
            mrgb, info = appearance_change(np.random.default_rng(args.seed), base, real.map_resolution, crowns, 0.8, real)
            gap = f"same photo, change strength {info['strength']}"
        tr = plan_fitting_trajectory(np.random.default_rng([args.seed, 1]), world, args.frames, cfg.drive)
        scene = make_real_scene(world)
        # overview on the ground photo at map resolution
        g_rgb, _ = map_image(ground, real.map_resolution)
        ov = g_rgb.copy()
        H = ov.shape[0]
        mr = real.map_resolution
        to_px = lambda xy: np.stack([(xy[:, 0] - world.pad) / mr, H - (xy[:, 1] - world.pad) / mr], 1)  # noqa: E731
        free = world.free
        n = free.shape[0]
        rr, cc = np.nonzero(~free)
        pxy = to_px(np.stack([(cc + 0.5) * world.nav_res, (n - rr - 0.5) * world.nav_res], 1)).astype(int)
        inside = (pxy[:, 0] >= 0) & (pxy[:, 1] >= 0) & (pxy[:, 0] < ov.shape[1]) & (pxy[:, 1] < H)
        tint = ov.copy()
        tint[pxy[inside, 1], pxy[inside, 0]] = (255, 0, 0)
        ov = cv2.addWeighted(ov, 0.75, tint, 0.25, 0)
        for o in world.objects:
            p = to_px(o[None, 1:3])[0]
            cv2.circle(ov, (int(p[0]), int(p[1])), max(1, int(o[4] / mr)), (255, 255, 0), 1)
            cv2.circle(ov, (int(p[0]), int(p[1])), 1, (120, 60, 0), -1)
        path = to_px(tr.xy).astype(np.int32)
        cv2.polylines(ov, [path.reshape(-1, 1, 2)], False, (255, 0, 255), 2)
        top = np.concatenate([_fit(_label(mrgb, f"map ({gap})"), 384), _fit(_label(ov, f"ground + {len(world.objects)} trees"), 384)], 1)
        rows = [top]
        ratio = int(round(cfg.drive.sim_rate / cfg.drive.camera_rate))
        for k in np.linspace(0, len(tr) - 1, 3).astype(int):
            T = tr.matrices([k])[0] @ Tbc
            rgb, depth = scene.render_camera(T, K, cam.width, cam.height, cam.max_range)
            # map crop: 60 m around the robot, north up, heading arrow
            c = to_px(tr.xy[k][None])[0] * (mr / mr)
            half = int(30.0 / mr)
            pad = cv2.copyMakeBorder(mrgb, half, half, half, half, cv2.BORDER_CONSTANT, value=(0, 0, 0))
            cx, cy = int(c[0]) + half, int(c[1]) + half
            crop = pad[cy - half:cy + half, cx - half:cx + half].copy()
            a = tr.yaw[k]
            tip = (int(half + 12 / mr * np.cos(a)), int(half - 12 / mr * np.sin(a)))
            cv2.arrowedLine(crop, (half, half), tip, (255, 0, 255), 2, tipLength=0.3)
            dvis = cv2.applyColorMap((np.clip(np.nan_to_num(depth, nan=80.0) / 40.0, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)[:, :, ::-1]
            row = np.concatenate([_label(rgb, f"camera t={tr.t[k]:.1f}s v={tr.speed[k]:.1f}m/s"), _fit(_label(crop, "map crop 60 m"), cam.height),
                                  _fit(_label(dvis, "depth 0-40 m"), cam.height)], 1)
            rows.append(row)
        w = max(r.shape[1] for r in rows)
        rows = [np.pad(r, ((0, 0), (0, w - r.shape[1]), (0, 0))) for r in rows]
        out = args.out / f"{place.name}.png"
        cv2.imwrite(str(out), np.concatenate(rows, 0)[:, :, ::-1])
        print(out, f"{len(world.objects)} trees, {world.free.mean() * 100:.0f} % drivable, route {np.hypot(*np.diff(tr.xy, axis=0).T).sum():.0f} m")


if __name__ == "__main__":
    main()
