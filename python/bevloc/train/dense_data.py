"""Training windows of the dense matcher (``bevloc.models.dense``): the classical mode's coloured
BEV of a drive, rendered exactly as ``bevloc localize`` renders it online, with the aerial crop
around the ground truth.

For every ``every``-th frame of a trajectory (once the window holds ``min_frames`` frames) the
window is ``LocalBev`` over the bag's own frames and odometry (so the odometry's drift inside the
window is in the sample, as online), and the crop is the map-aligned raster of ``crop`` cells of
the BEV's cell size centred on the ground-truth position of the window's last frame (``crop`` odd:
the ground truth lies on the centre cell), cut by the same ``extract_chips`` call as the matcher's.
A folder's windows are one ``.npz`` (written atomically):

* ``colour`` (N, 3, nx, ny) uint8 and ``weight`` (N, nx, ny) uint8: ``LocalBev.render`` x 255;
* ``aerial`` (N, 3, S, S) uint8 and ``valid`` (N, S, S) bool: the crop (axis 0 east, 1 north);
* ``yaw`` (N,) float64: the ground-truth heading of the last frame, rad (ENU, CCW from east);
* ``group`` (N,) int32: the trajectory (place) a window comes from, and ``names``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .._progress import progress as progress_bar
from ..data import BagMapDataset, SampleConfig, SynthDataset
from ..errors import ConfigError
from ..maps.tiling import extract_chips
from ..matching.classical import ClassicalConfig, LocalBev

__all__ = ["DenseWindows", "build_windows", "load_windows", "cached_windows"]


@dataclass
class DenseWindows:
    """The arrays of a windows file (module doc)."""

    colour: np.ndarray
    weight: np.ndarray
    aerial: np.ndarray
    valid: np.ndarray
    yaw: np.ndarray
    group: np.ndarray
    names: list[str]
    cell: float

    def __len__(self) -> int:
        return len(self.yaw)


def _members(root: Path, split: str) -> list[tuple[str, BagMapDataset]]:
    """(name, dataset) of every trajectory group of a ``bevloc synth`` folder's split."""
    doc = json.loads((root / "splits.json").read_text())
    real = doc.get("format") == "bevloc-synth-real/1"
    if not real and split == "dev":
        raise ConfigError(f"{root}: a synthetic world has splits train, val and test, not dev")
    ds = SynthDataset(root, split, config=SampleConfig(window=1))
    if real:
        return list(zip(ds.places, ds.datasets))
    return [(root.name, ds)]


def build_windows(root: str | Path, split: str, out: str | Path, every: int = 2, crop: int = 187,
                  cfg: ClassicalConfig = ClassicalConfig(), min_frames: int = 3, progress: bool = True) -> DenseWindows:
    """Render the windows of ``root``'s ``split`` (module doc) into ``out`` (.npz) and return them."""
    if crop % 2 != 1:
        raise ConfigError(f"crop: expected an odd number of cells (ground truth on the centre cell), got {crop}")
    root = Path(root)
    cell = float(cfg.grid.voxel_size[0])
    cols, weights, aer, val, yaws, groups, names = [], [], [], [], [], [], []
    members = _members(root, split)
    for name, ds in progress_bar(members, desc=f"windows {root.name}/{split}", disable=not progress):
        for s, cache in enumerate(ds.caches):
            g = len(names)
            names.append(name if len(ds.caches) == 1 else f"{name}/{cache.bag.stem}")
            odom = cache.meta["odom"]
            if not np.all(np.isfinite(odom)):
                raise ConfigError(f"{cache.bag}: the dense windows need the bag's odometry on every frame")
            window = LocalBev(cfg, min_frames=min_frames)
            for i in range(cache.n):
                rgb, depth = cache.frames(np.array([i]))
                window.add_images(rgb[0], depth[0], cache.meta["K"][i], cache.meta["T_base_cam"], odom[i])
                if not window.ready() or (i - (min_frames - 1)) % every:
                    continue
                gt = ds.gt[s][i]
                if not ds.map.contains(gt[None, :2])[0]:
                    continue
                colour, weight = window.render()
                chips = extract_chips(ds.map, gt[None, :2], [0.0], crop, chip_resolution=cell)
                cols.append(np.round(colour * 255).astype(np.uint8))
                weights.append(np.round(weight * 255).astype(np.uint8))
                aer.append(chips.images[0][..., :3].transpose(2, 0, 1).astype(np.uint8))
                val.append(chips.valid[0].astype(bool))
                yaws.append(float(gt[2]))
                groups.append(g)
    if not yaws:
        raise ConfigError(f"{root}/{split}: no window")
    w = DenseWindows(np.stack(cols), np.stack(weights), np.stack(aer), np.stack(val), np.asarray(yaws),
                     np.asarray(groups, np.int32), names, cell)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        np.savez(tmp, colour=w.colour, weight=w.weight, aerial=w.aerial, valid=w.valid, yaw=w.yaw, group=w.group,
                 names=np.asarray(names), cell=np.float64(cell))
    return w


def load_windows(path: str | Path) -> DenseWindows:
    """A windows file written by ``build_windows``."""
    with np.load(path) as z:
        return DenseWindows(z["colour"], z["weight"], z["aerial"], z["valid"], z["yaw"], z["group"],
                            [str(n) for n in z["names"]], float(z["cell"]))


def cached_windows(root: str | Path, split: str, cache_dir: str | Path, **kwargs) -> DenseWindows:
    """``build_windows`` once per (folder, split) into ``cache_dir``; later calls read the file."""
    root = Path(root)
    path = Path(cache_dir) / f"{root.resolve().name}-{split}.npz"
    if path.is_file():
        return load_windows(path)
    return build_windows(root, split, path, **kwargs)

