"""``generate_real``: ``bevloc synth OUT --orthophotos ...`` / ``--preset real``.

Layout of ``OUT``::

    splits.json                 format "bevloc-synth-real/1": places per split, per-place
                                sources/dates/appearance change, generation time, CPU time, size
    places/<place>/             one ordinary ``bevloc synth`` folder per place:
        splits.json             format "bevloc-synth/1" with the place's trajectories under
                                "train", "val" or (dev places) "test" (and "dev")
        map.tif, map.yaml, map.png   the map date at ``RealConfig.map_resolution`` (RGB)
        <traj>.bag, <traj>.gt.tum

so ``SynthDataset(OUT/places/<p>, split)``, ``bevloc train OUT/places/<p>`` and
``bevloc eval OUT/places/<dev place>`` work per place, and ``SynthDataset(OUT, split)`` pools
the places of a split.

Splits are by place, never by frame: within each group (a naip-ca city, or "ortho" for the other
orthophotos) places are shuffled with the seed and the first ``dev_fraction`` go to the
development set, the next ``val_fraction`` to validation, the rest to training.

Map date: a place with several dates renders the ground from one date and takes another date's
file as its map (both drawn per place); a single-date place's map is the same photo after
``realworld.appearance_change`` with a strength drawn from ``RealConfig.gap_strength``.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from .._atomic import write_text_atomic
from .._progress import progress as progress_bar
from ..errors import ConfigError
from ..maps import AerialMap, save_map
from .config import RealConfig, SynthConfig
from .export import write_trajectory
from .objects import tree_statistics
from .ortho import Place, PlaceImage, discover_places, read_image
from .realroutes import plan_fitting_trajectory
from .realworld import appearance_change, build_real_world, make_real_scene
from .splits import PlannedTrajectory

__all__ = ["assign_splits", "resample_exact", "map_image", "generate_real", "aerial_sources"]

SPLITS = ("train", "val", "dev")


def aerial_sources(aerial_dir: Path) -> list[str]:
    """``--preset real``'s sources: every naip-ca place and every ortho file, the JPG without
    georeference at its documented 0.1 m/px."""
    naip, ortho = aerial_dir / "naip-ca", aerial_dir / "ortho"
    for d in (naip, ortho):
        if not d.is_dir():
            raise ConfigError(f"--preset real: {d} not found (the shared aerial data; set BEVLOC_SHARED_DATA)")
    out = [str(naip)] + [str(p) for p in sorted(ortho.glob("*.tif"))]
    out += [f"{p}:0.1" for p in sorted(ortho.glob("*.jpg"))]
    return out


def assign_splits(places: list[Place], real: RealConfig, seed: int) -> dict[str, str]:
    """place name -> "train" / "val" / "dev" (module docstring)."""
    groups: dict[str, list[str]] = {}
    for p in places:
        groups.setdefault(p.group, []).append(p.name)
    out = {}
    for g in sorted(groups):
        names = sorted(groups[g])
        rng = np.random.default_rng([seed, 17, *[ord(c) for c in g]])
        names = [names[i] for i in rng.permutation(len(names))]
        n = len(names)
        n_dev = int(round(real.dev_fraction * n)) if n >= 3 else 0
        n_val = int(round(real.val_fraction * n)) if n >= 3 else 0
        if n >= 3:
            n_dev, n_val = max(1, n_dev), max(1, n_val)
        for i, name in enumerate(names):
            out[name] = "dev" if i < n_dev else "val" if i < n_dev + n_val else "train"
    return out


def resample_exact(img: np.ndarray, res: float, new_res: float, nearest: bool = False) -> np.ndarray:
    """``img`` (H, W[, C]) at ``res`` m/px resampled to exactly ``new_res`` m/px over
    floor(extent / new_res) pixels from the upper-left corner (anti-aliased when coarser)."""
    H, W = img.shape[:2]
    h, w = int(np.floor(H * res / new_res + 1e-6)), int(np.floor(W * res / new_res + 1e-6))
    s = new_res / res
    src = img
    if s > 1.0 and not nearest:
        src = cv2.GaussianBlur(img, (0, 0), 0.45 * s)
    M = np.array([[s, 0.0, 0.5 * s - 0.5], [0.0, s, 0.5 * s - 0.5]])
    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(src, M, (w, h), flags=flags, borderMode=cv2.BORDER_REPLICATE)


def map_image(img: PlaceImage, map_res: float) -> tuple[np.ndarray, np.ndarray]:
    """(rgb, valid) of the map date ``img`` at ``map_res``: what ``map.tif`` holds."""
    rgb = resample_exact(img.rgb, img.resolution, map_res)
    valid = resample_exact(img.valid.astype(np.uint8), img.resolution, map_res, nearest=True) > 0
    rgb = np.where(valid[..., None], rgb, 0).astype(np.uint8)
    return rgb, valid


def _same_grid(a: PlaceImage, b: PlaceImage) -> bool:
    return (a.rgb.shape == b.rgb.shape and abs(a.resolution - b.resolution) < 1e-6 * a.resolution
            and np.allclose(a.top_left, b.top_left, atol=1e-3) and a.crs == b.crs)


def _place(place: Place, split: str, cfg: SynthConfig, real: RealConfig, stats, seed: int, out: Path,
           index0: int, bar) -> dict:
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 23, *[ord(c) for c in place.name]])
    dates = sorted(place.dates)
    if len(dates) >= 2:
        g_date = str(rng.choice(dates))
        m_date = str(rng.choice([d for d in dates if d != g_date]))
        ground = read_image(place.dates[g_date], place.resolution)
        mimg = read_image(place.dates[m_date], place.resolution)
        if not _same_grid(ground, mimg):
            raise ConfigError(f"place {place.name}: {place.dates[g_date]} and {place.dates[m_date]} are not on the same grid "
                              "(the dates of one place must share bounds, resolution and CRS)")
        map_valid = mimg.valid
    else:
        g_date = m_date = dates[0]
        ground = read_image(place.dates[g_date], place.resolution)
        mimg, map_valid = None, ground.valid
    pseed = int(rng.integers(2**31))
    world, crowns = build_real_world(cfg, real, ground, map_valid, stats, pseed)
    # the map date
    if mimg is not None:
        map_rgb, map_valid_px = map_image(mimg, real.map_resolution)
        gap = {"kind": "cross_date", "ground_date": g_date, "map_date": m_date, "strength": None}
        map_source = str(place.dates[m_date])
    else:
        base_rgb, map_valid_px = map_image(ground, real.map_resolution)
        strength = float(rng.uniform(*real.gap_strength))
        changed, info = appearance_change(rng, base_rgb, real.map_resolution, crowns, strength, real)
        map_rgb = np.where(map_valid_px[..., None], changed, 0).astype(np.uint8)
        gap = {"kind": "appearance_change", "ground_date": g_date, "map_date": g_date, **info}
        map_source = str(place.dates[g_date])
    pdir = out / "places" / place.name
    pdir.mkdir(parents=True, exist_ok=True)
    amap = AerialMap(image=map_rgb, resolution=real.map_resolution, top_left=ground.top_left, crs=ground.crs, valid=map_valid_px)
    save_map(amap, pdir / "map.tif", pdir / "map.yaml")
    # trajectories
    free_area = float(world.free.sum()) * world.nav_res ** 2
    n_max = real.max_dev_trajectories if split == "dev" else real.max_trajectories
    n_traj = int(np.clip(round(free_area / real.area_per_trajectory_m2), 1, n_max))
    frames = real.frames_dev if split == "dev" else real.frames_train
    inner = "test" if split == "dev" else split
    pcfg = replace(world.config, splits=replace(cfg.splits, frames=frames, test_frames=frames))
    world = replace(world, config=pcfg)
    scene = make_real_scene(world)
    trajs, names = {}, []
    t_world = time.perf_counter() - t0
    for k in range(n_traj):
        tr = plan_fitting_trajectory(np.random.default_rng([pseed, k]), world, frames, cfg.drive)
        name = f"{split}_{k:02d}"
        plan = PlannedTrajectory(name, inner, tr)
        res = write_trajectory(world, scene, plan, pdir, index0 + k, bar.update if bar is not None else None)
        step = np.hypot(*np.diff(tr.xy, axis=0).T)
        trajs[name] = {"split": inner, "bag": res.bag.name, "gt": res.tum.name, "frames": res.frames,
                       "duration_s": round(float(tr.t[-1]), 2), "length_m": round(float(step.sum()), 1),
                       "speed_range_m_s": [round(float(tr.speed.min()), 2), round(float(tr.speed.max()), 2)],
                       "gps_outages_s": [[round(a, 2), round(b, 2)] for a, b in res.gps_outages]}
        names.append(name)
    mapinfo = {"tif": "map.tif", "yaml": "map.yaml", "resolution": real.map_resolution, "size_px": [int(map_rgb.shape[1]), int(map_rgb.shape[0])],
               "crs": ground.crs, "top_left": list(ground.top_left), "source": map_source,
               "source_resolution": ground.resolution, "ground_source": str(place.dates[g_date]), "domain_gap": gap}
    wdoc = {"dir": ".", "map": mapinfo, "trajectories": trajs, "train": [], "val": [], "test": [],
            "crs_origin": list(world.config.world.crs_origin), "world_size_m": round(world.size, 2),
            "objects": int(len(world.objects)), "world_build_s": round(t_world, 2)}
    wdoc[inner] = names
    if split == "dev":
        wdoc["dev"] = names
    doc = {"format": "bevloc-synth/1", "seed": pseed, "ros2": cfg.ros2, "frames_per_trajectory": frames,
           "frames_per_test_trajectory": frames, "camera_rate_hz": cfg.drive.camera_rate,
           "image_size": [cfg.camera.width, cfg.camera.height], "place": place.name, "place_split": split,
           "run_seed": seed, "world": wdoc}
    info = {"dir": f"places/{place.name}", "split": split, "group": place.group,
            "dates": {k: str(v) for k, v in place.dates.items()}, "map": mapinfo,
            "trajectories": names, "frames": int(sum(t["frames"] for t in trajs.values())),
            "length_m": round(sum(t["length_m"] for t in trajs.values()), 1),
            "image_size_m": [round(v, 1) for v in world.image_size], "trees": int(len(world.objects)),
            "drivable_m2": round(free_area, 0), "build_s": round(t_world, 2), "total_s": round(time.perf_counter() - t0, 2)}
    doc["place_info"] = info
    write_text_atomic(pdir / "splits.json", json.dumps(doc, indent=2) + "\n")
    return info


def generate_real(cfg: SynthConfig, real: RealConfig, sources: list[str], out_dir: str | Path,
                  progress: bool = True) -> Path:
    """Generate one world per orthophoto place into ``out_dir`` (module docstring); returns the
    path of the top-level ``splits.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    places = discover_places(sources)
    if not places:
        raise ConfigError("--orthophotos: no place found")
    split_of = assign_splits(places, real, cfg.seed)
    stats = tree_statistics()
    total = sum(real.frames_dev if split_of[p.name] == "dev" else real.frames_train for p in places)
    bar = progress_bar(total=total, unit="frame", desc="bevloc synth (real)", disable=not progress)
    doc: dict = {"format": "bevloc-synth-real/1", "seed": cfg.seed, "ros2": cfg.ros2,
                 "camera_rate_hz": cfg.drive.camera_rate, "image_size": [cfg.camera.width, cfg.camera.height],
                 "map_resolution": real.map_resolution, "frames_train_val": real.frames_train, "frames_dev": real.frames_dev,
                 "tree_statistics": stats.source, "sources": list(sources), "places": {}}
    # development places first (their localization can start while the rest is generated); a
    # place whose folder already holds its splits.json from the same seed is kept (resume)
    order = sorted(places, key=lambda p: (SPLITS[::-1].index(split_of[p.name]), p.name))
    index = {p.name: 1000 * i for i, p in enumerate(places)}  # sensor-noise stream / start stamp per place
    resumed = 0
    for p in order:
        done = out / "places" / p.name / "splits.json"
        info = None
        if done.is_file():
            prev = json.loads(done.read_text())
            if prev.get("run_seed") == cfg.seed and prev.get("place_split") == split_of[p.name] and "place_info" in prev:
                info = prev["place_info"]
                bar.update(info["frames"])
                resumed += 1
        if info is None:
            info = _place(p, split_of[p.name], cfg, real, stats, cfg.seed, out, index[p.name], bar)
        doc["places"][p.name] = info
        bar.total = max(bar.total, bar.n)
    bar.close()
    for s in SPLITS:
        doc[s] = [n for n in sorted(doc["places"]) if doc["places"][n]["split"] == s]
    doc["counts"] = {s: {"places": len(doc[s]), "trajectories": sum(len(doc["places"][n]["trajectories"]) for n in doc[s]),
                         "frames": sum(doc["places"][n]["frames"] for n in doc[s])} for s in SPLITS}
    doc["resumed_places"] = resumed  #: places kept from an earlier run (generation_s/cpu_s exclude them)
    doc["generation_s"] = round(time.perf_counter() - t0, 1)
    doc["cpu_s"] = round(time.process_time() - c0, 1)
    doc["disk_bytes"] = int(sum(q.stat().st_size for q in out.rglob("*") if q.is_file() and ".cache" not in q.parts))
    path = out / "splits.json"
    write_text_atomic(path, json.dumps(doc, indent=2) + "\n")
    return path
