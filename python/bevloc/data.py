"""Torch datasets over a synthetic world folder (``bevloc synth`` output) or bags + a map.

A sample is a window of ``B`` consecutive frames with their odometry and ground-truth poses,
plus the aerial map around the robot: the map-aligned local crop, its grid of non-intersecting
cells (the paper's coarse-matching samples) and the chip at the ground-truth pose (the fine
positive), all cut by the ``bevloc.maps`` tiling wrappers (Rust kernels).

Decoded frames are cached on disk per trajectory as memory maps (``rgb.u8`` (N, H, W, 3) and
``depth.u16`` (N, H, W) millimetres, lossless w.r.t. the bag's 16UC1 depth) plus ``meta.npz``;
the first use streams the bag once with ``bevloc.io.BagReader``, later epochs and DataLoader
workers only read the maps. Memory maps are opened lazily in each process, so the dataset is
fork-safe (``num_workers >= 2``). A cache records which bag it holds (path, size, modification time)
and is rebuilt when asked for another one.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from .errors import BagError, ConfigError
from .io import BagReader
from .maps import load_map
from .maps.tiling import extract_cells, extract_chips, rotate_crop
from .trajectory import read_tum
from .types import wrap_angle

__all__ = ["SampleConfig", "FrameCache", "BagMapDataset", "SynthDataset", "PlacesDataset", "PooledDataset"]

_CACHE_VERSION = 1


@dataclass(frozen=True)
class SampleConfig:
    """What one training sample holds."""

    window: int = 4  #: B consecutive frames per sample (the paper's batch of time steps)
    stride: int = 1  #: frame step inside a window
    step: int = 1  #: first-frame step between consecutive samples
    crop_size: int = 378  #: local aerial crop, px (the paper's S_crop)
    cell_size: int = 32  #: coarse cell, px (the paper's S_cell)
    chip_size: int = 32  #: fine chip at the ground-truth pose, px

    def __post_init__(self) -> None:
        for name in ("window", "stride", "step", "crop_size", "cell_size", "chip_size"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"SampleConfig.{name}: expected >= 1, got {getattr(self, name)}")
        if self.cell_size > self.crop_size:
            raise ConfigError(f"SampleConfig.cell_size: expected <= crop_size {self.crop_size}, got {self.cell_size}")


class FrameCache:
    """Decoded frames of one bag on disk (see the module docstring); build once, read many."""

    def __init__(self, bag: str | Path, cache_dir: str | Path) -> None:
        self.bag = Path(bag)
        self.dir = Path(cache_dir)
        if self._cached_source() != self._source():
            self._build()
        with np.load(self.dir / "meta.npz") as m:
            self.meta = {k: m[k] for k in m.files}
        self.n, self.h, self.w = (int(v) for v in self.meta["shape"])
        self._pid: int | None = None
        self._rgb: np.ndarray | None = None
        self._depth: np.ndarray | None = None

    def _source(self) -> str:
        """Which bag a cache holds: its resolved path, size and modification time. A cache folder
        of another bag (two places' ``dev_00.bag`` under one cache root) or of an older version of
        this one is rebuilt, never read."""
        try:
            st = self.bag.stat()
        except FileNotFoundError:
            raise BagError(f"{self.bag}: no such bag file or directory") from None
        return f"{_CACHE_VERSION}:{self.bag.resolve()}:{st.st_size}:{st.st_mtime_ns}"

    def _cached_source(self) -> str | None:
        try:
            with np.load(self.dir / "meta.npz") as m:
                return str(m["source"]) if "source" in m.files else None
        except (OSError, ValueError):
            return None

    def _build(self) -> None:
        self.dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{self.dir.name}.", dir=self.dir.parent))
        try:
            stamps, K, odom = [], [], []
            with open(tmp / "rgb.u8", "wb") as frgb, open(tmp / "depth.u16", "wb") as fd, BagReader(self.bag) as r:
                shape = None
                for f in r:
                    shape = shape or f.rgb.shape[:2]
                    frgb.write(np.ascontiguousarray(f.rgb).tobytes())
                    mm = np.where(np.isfinite(f.depth), np.round(f.depth * 1000.0), 0).clip(0, 65535)
                    fd.write(mm.astype(np.uint16).tobytes())
                    stamps.append(f.stamp)
                    K.append(f.K)
                    odom.append(f.odom if f.odom is not None else np.full(3, np.nan))
                    T_base_cam = f.T_base_cam
            if not stamps:
                raise ConfigError(f"{self.bag}: no synchronised frames")
            np.savez(tmp / "meta.npz", version=_CACHE_VERSION, source=self._source(), shape=np.array([len(stamps), *shape]),
                     stamps=np.asarray(stamps), K=np.asarray(K), odom=np.asarray(odom), T_base_cam=T_base_cam)
            if self.dir.exists():
                shutil.rmtree(self.dir)
            os.replace(tmp, self.dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _open(self) -> None:
        if self._pid != os.getpid():  # (re)open in every process: fork-safe
            self._rgb = np.memmap(self.dir / "rgb.u8", np.uint8, "r", shape=(self.n, self.h, self.w, 3))
            self._depth = np.memmap(self.dir / "depth.u16", np.uint16, "r", shape=(self.n, self.h, self.w))
            self._pid = os.getpid()

    def frames(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """rgb (B, H, W, 3) uint8 and depth (B, H, W) float32 metres (NaN invalid)."""
        self._open()
        rgb = np.array(self._rgb[idx])
        d = np.array(self._depth[idx]).astype(np.float32) / 1000.0
        d[d == 0] = np.nan
        return rgb, d

    def __getstate__(self) -> dict:
        s = self.__dict__.copy()
        s.update(_pid=None, _rgb=None, _depth=None)
        return s


class BagMapDataset(Dataset):
    """Samples from bags with ground truth (TUM) over one aerial map.

    ``sequences``: (bag path, TUM path) pairs; ``map_path``: GeoTIFF or YAML map (world = the map
    CRS, as the TUM poses); ``cache_dir``: where decoded frames are kept."""

    def __init__(self, sequences: list[tuple[str | Path, str | Path]], map_path: str | Path,
                 cache_dir: str | Path, config: SampleConfig = SampleConfig()) -> None:
        if not sequences:
            raise ConfigError("sequences: expected at least one (bag, tum) pair")
        self.config = config
        self.map = load_map(map_path)
        self.caches, self.gt = [], []
        for bag, tum in sequences:
            if not Path(tum).is_file():
                raise ConfigError(f"ground truth {tum} not found for bag {bag}")
            cache = FrameCache(bag, Path(cache_dir) / Path(bag).stem)
            rows = read_tum(tum)
            ts, poses = rows[:, 0], rows[:, 1:]
            st = cache.meta["stamps"]
            j = np.clip(np.searchsorted(ts, st), 1, len(ts) - 1)
            j -= (st - ts[j - 1]) < (ts[j] - st)
            if np.max(np.abs(ts[j] - st)) > 0.011:
                raise ConfigError(f"{tum}: no ground-truth pose within 11 ms of some frames of {bag}")
            self.caches.append(cache)
            self.gt.append(poses[j])
        span = (config.window - 1) * config.stride
        self.index = [(s, i) for s, c in enumerate(self.caches) for i in range(0, c.n - span, config.step)]
        if not self.index:
            raise ConfigError(f"no sequence has {span + 1} frames for a window of {config.window} (stride {config.stride})")

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        return self.sample(k)

    def sample(self, k: int, crop_offset: tuple[float, float] = (0.0, 0.0)) -> dict[str, torch.Tensor]:
        """Window ``k``; the crop (and its cells) is centred at the last ground-truth position plus
        ``crop_offset`` (m, world frame). At inference the crop is centred on the *estimate*, so the
        robot is anywhere in its cell: training samples draw this offset (``TrainSamples``)."""
        c = self.config
        s, i = self.index[k]
        idx = i + c.stride * np.arange(c.window)
        cache, gt = self.caches[s], self.gt[s][idx]
        rgb, depth = cache.frames(idx)
        last = gt[-1]
        centre = last[:2] + np.asarray(crop_offset, dtype=np.float64).reshape(2)
        if not self.map.contains(centre[None])[0]:
            centre = last[:2]
        crop = rotate_crop(self.map, centre, 0.0, c.crop_size)
        cells = extract_cells(self.map, centre, c.crop_size, c.cell_size)
        chip = extract_chips(self.map, last[None, :2], [float(last[2])], c.chip_size)
        d = np.hypot(*(cells.centers - last[:2]).T)
        odom = cache.meta["odom"][idx]
        # T_ref_k: pose of window frame k in the reference (last) frame's body frame
        dxy = odom[:, :2] - odom[-1, :2]
        c, sn = np.cos(odom[-1, 2]), np.sin(odom[-1, 2])
        rel = np.column_stack([c * dxy[:, 0] + sn * dxy[:, 1], -sn * dxy[:, 0] + c * dxy[:, 1], wrap_angle(odom[:, 2] - odom[-1, 2])])
        t = torch.from_numpy
        return {
            "rgb": t(rgb), "depth": t(depth), "K": t(cache.meta["K"][idx]),
            "T_base_cam": t(cache.meta["T_base_cam"]), "stamp": t(cache.meta["stamps"][idx]),
            "odom": t(odom), "odom_rel": t(rel), "gt": t(gt),
            "crop": t(crop.images), "crop_valid": t(crop.valid),
            "cells": t(cells.images), "cell_centers": t(cells.centers), "cells_valid": t(cells.valid),
            "positive_cell": torch.tensor(int(np.argmin(d))),
            "chip": t(chip.images[0]), "chip_valid": t(chip.valid[0]),
        }


class SynthDataset(BagMapDataset):
    """A split (``train``/``val``/``test``) of a ``bevloc synth`` folder; ``world="heldout"``
    reads the held-out world's test trajectories. Cache default: ``<root>/.cache``.

    A real-orthophoto folder (``bevloc synth --orthophotos`` / ``--preset real``, format
    ``bevloc-synth-real/1``) gives a ``PlacesDataset`` instead: the places of split ``train``,
    ``val`` or ``dev``, each over its own map."""

    def __new__(cls, root: str | Path, split: str = "train", *args, **kwargs):
        p = Path(root) / "splits.json"
        if cls is SynthDataset and p.is_file() and json.loads(p.read_text()).get("format") == "bevloc-synth-real/1":
            return PlacesDataset(root, split, cache_dir=kwargs.get("cache_dir"), config=kwargs.get("config", SampleConfig()))
        return super().__new__(cls)

    def __init__(self, root: str | Path, split: str = "train", world: str = "world",
                 cache_dir: str | Path | None = None, config: SampleConfig = SampleConfig()) -> None:
        root = Path(root)
        if not (root / "splits.json").is_file():
            raise ConfigError(f"{root}: no splits.json (not a `bevloc synth` folder)")
        doc = json.loads((root / "splits.json").read_text())
        if world not in doc:
            raise ConfigError(f"world: expected one of {[k for k in ('world', 'heldout') if k in doc]}, got {world!r}")
        wd = doc[world]
        if split not in ("train", "val", "test"):
            raise ConfigError(f"split: expected 'train', 'val' or 'test', got {split!r}")
        base = root / wd["dir"]
        names = wd.get(split, [])
        if not names:
            raise ConfigError(f"{root}: the {world} has no {split!r} trajectories")
        seqs = [(base / wd["trajectories"][n]["bag"], base / wd["trajectories"][n]["gt"]) for n in names]
        super().__init__(seqs, base / wd["map"]["tif"], Path(cache_dir) if cache_dir else root / ".cache" / world, config)


class PooledDataset(Dataset):
    """Several window datasets (``BagMapDataset``, ``PlacesDataset`` or another pool) read as one;
    ``map_of(k)`` is sample ``k``'s own map. All members must share one map resolution (the sample
    geometry is in map pixels).

    ``balance=True`` repeats the windows of the smaller members until each member has as many
    index entries as the largest, so every member gets an equal share of an epoch (``TrainSamples``
    seeds each entry from its index, so a repeated window gets its own offsets and jitter)."""

    def __init__(self, datasets: list, balance: bool = False) -> None:
        if not datasets:
            raise ConfigError("datasets: expected at least one")
        res = {round(float(_resolution(d)), 9) for d in datasets}
        if len(res) > 1:
            raise ConfigError(f"datasets: maps of different resolutions {sorted(res)} m/px cannot be pooled (the samples are cut in map pixels)")
        self.datasets = list(datasets)
        self.config = self.datasets[0].config
        self.map_resolution = float(_resolution(self.datasets[0]))
        most = max(len(d) for d in self.datasets)
        self.index = [(d, k % len(ds)) for d, ds in enumerate(self.datasets)
                      for k in range(most if balance else len(ds))]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        return self.sample(k)

    def sample(self, k: int, crop_offset: tuple[float, float] = (0.0, 0.0)) -> dict[str, torch.Tensor]:
        """Window ``k`` of the pool (``BagMapDataset.sample``)."""
        d, i = self.index[k]
        return self.datasets[d].sample(i, crop_offset)

    def map_of(self, k: int):
        """The aerial map of sample ``k``."""
        d, i = self.index[k]
        inner = self.datasets[d]
        return inner.map_of(i) if hasattr(inner, "map_of") else inner.map

    @property
    def map(self):
        """The first member's map (every member's has the same resolution)."""
        return self.datasets[0].map


def _resolution(ds) -> float:
    return ds.map_resolution if hasattr(ds, "map_resolution") else ds.map.resolution


class PlacesDataset(PooledDataset):
    """The places of one split of a real-orthophoto ``bevloc synth`` folder pooled into one
    dataset; each place is a ``SynthDataset`` over its own ``map.tif`` (all maps share one
    resolution, ``splits.json``'s ``map_resolution``)."""

    def __init__(self, root: str | Path, split: str = "train", cache_dir: str | Path | None = None,
                 config: SampleConfig = SampleConfig()) -> None:
        root = Path(root)
        doc = json.loads((root / "splits.json").read_text())
        if split not in ("train", "val", "dev"):
            raise ConfigError(f"split: a real-orthophoto folder has splits 'train', 'val' and 'dev', got {split!r}")
        names = doc.get(split, [])
        if not names:
            raise ConfigError(f"{root}: no {split!r} place")
        cache = Path(cache_dir) if cache_dir else root / ".cache"
        inner = "test" if split == "dev" else split
        self.places = list(names)
        super().__init__([SynthDataset(root / doc["places"][n]["dir"], inner, cache_dir=cache / n, config=config) for n in names])
