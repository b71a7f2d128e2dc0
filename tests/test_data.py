"""bevloc.data: the cached torch dataset over a small synthetic world."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module

from bevloc import _core
from bevloc.errors import BevlocError, ConfigError

pytestmark = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="bevloc._core.Scene (synth-render) not built")


@pytest.fixture(scope="module")
def world(tiny_world) -> Path:
    return tiny_world(16)


def _config():
    from bevloc.data import SampleConfig

    return SampleConfig(window=4, crop_size=96, cell_size=32, chip_size=32)


def test_sample_contents_match_the_bag(world: Path):
    from bevloc.data import SynthDataset
    from bevloc.trajectory import read_tum
    from bevloc.io import BagReader

    ds = SynthDataset(world, "train", config=_config())
    assert len(ds) == 16 - 3
    s = ds[2]
    assert s["rgb"].shape == (4, 120, 160, 3) and s["rgb"].dtype == torch.uint8
    assert s["depth"].shape == (4, 120, 160) and s["depth"].dtype == torch.float32
    with BagReader(world / "train_00.bag") as r:
        frames = [f for f in r][2:6]
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(s["rgb"][k].numpy(), f.rgb)
        np.testing.assert_allclose(s["depth"][k].numpy(), f.depth, atol=5e-4, equal_nan=True)
        np.testing.assert_allclose(s["odom"][k].numpy(), f.odom, atol=1e-9)
    gt = read_tum(world / "train_00.gt.tum")[:, 1:]
    np.testing.assert_allclose(s["gt"].numpy(), gt[2:6])
    assert s["cells"].shape == (9, 32, 32, 3) and s["cell_centers"].shape == (9, 2)
    c = s["cell_centers"][s["positive_cell"]].numpy()
    assert np.hypot(*(c - gt[5, :2])) <= 32 * 0.3 * np.sqrt(0.5) + 1e-6  # the GT lies in that cell
    assert s["crop"].shape == (96, 96, 3) and s["chip"].shape == (32, 32, 3)
    np.testing.assert_allclose(s["odom_rel"][-1].numpy(), 0.0)
    odom = s["odom"].numpy()

    def se2(p):
        c, sn = np.cos(p[2]), np.sin(p[2])
        return np.array([[c, -sn, p[0]], [sn, c, p[1]], [0.0, 0.0, 1.0]])

    for k in range(len(odom)):  # odom_rel[k] = T_ref_k = inv(T_odom_ref) T_odom_k
        T = np.linalg.inv(se2(odom[-1])) @ se2(odom[k])
        np.testing.assert_allclose(s["odom_rel"][k].numpy(), [T[0, 2], T[1, 2], np.arctan2(T[1, 0], T[0, 0])], atol=1e-9)


def test_cache_is_reused(world: Path, monkeypatch):
    import bevloc.io

    from bevloc.data import SynthDataset

    SynthDataset(world, "train", config=_config())  # builds (or finds) the cache

    def boom(*a, **k):
        raise AssertionError("the bag was decoded again")

    monkeypatch.setattr(bevloc.io, "BagReader", boom)
    ds = SynthDataset(world, "train", config=_config())
    assert (world / ".cache" / "world" / "train_00" / "rgb.u8").is_file()
    assert ds[0]["rgb"].shape[0] == 4


def test_a_cache_folder_of_another_bag_is_rebuilt(world: Path, tmp_path: Path, monkeypatch):
    import shutil

    import bevloc.data
    from bevloc.data import FrameCache

    decoded: list[Path] = []
    reader = bevloc.data.BagReader

    def counting(path, *a, **k):
        decoded.append(Path(path))
        return reader(path, *a, **k)

    monkeypatch.setattr(bevloc.data, "BagReader", counting)
    # two places' bags with one name under one cache root (what tools/real_dev_recall.py once did)
    for place in ("a", "b"):
        (tmp_path / place).mkdir()
        shutil.copy(world / "train_00.bag", tmp_path / place / "dev_00.bag")
    cache = tmp_path / "cache" / "dev_00"
    FrameCache(tmp_path / "a" / "dev_00.bag", cache)
    FrameCache(tmp_path / "a" / "dev_00.bag", cache)  # the same bag: reused
    second = FrameCache(tmp_path / "b" / "dev_00.bag", cache)  # another bag: rebuilt
    assert decoded == [tmp_path / "a" / "dev_00.bag", tmp_path / "b" / "dev_00.bag"]
    assert str(tmp_path / "b" / "dev_00.bag") in str(second.meta["source"])
    with pytest.raises(BevlocError, match="no such bag"):
        FrameCache(tmp_path / "missing.bag", tmp_path / "cache" / "missing")


def test_loader_with_two_workers(world: Path):
    from torch.utils.data import DataLoader

    from bevloc.data import SynthDataset

    ds = SynthDataset(world, "train", config=_config())
    ref = [ds[i]["gt"] for i in range(len(ds))]
    dl = DataLoader(ds, batch_size=3, num_workers=2, shuffle=False)
    got = torch.cat([b["gt"] for b in dl])
    torch.testing.assert_close(got, torch.stack(ref))
    b = next(iter(dl))
    assert b["cells"].shape == (3, 9, 32, 32, 3)


def test_bad_arguments(world: Path):
    from bevloc.data import SampleConfig, SynthDataset

    with pytest.raises(ConfigError, match="split"):
        SynthDataset(world, "everything")
    with pytest.raises(ConfigError, match="no 'test' trajectories"):
        SynthDataset(world, "test")
    with pytest.raises(ConfigError, match="window"):
        SynthDataset(world, "train", config=SampleConfig(window=40))
    with pytest.raises(ConfigError, match="cell_size"):
        SampleConfig(crop_size=16, cell_size=32)
    with pytest.raises(ConfigError, match="no splits.json"):
        SynthDataset(world / "nowhere")
    with pytest.raises(ConfigError, match="world"):
        SynthDataset(world, "train", world="heldout")


def test_bag_map_dataset_needs_ground_truth(world: Path, tmp_path: Path):
    from bevloc.data import BagMapDataset

    with pytest.raises(ConfigError, match="ground truth"):
        BagMapDataset([(world / "train_00.bag", tmp_path / "missing.tum")], world / "map.tif", tmp_path)
    with pytest.raises(ConfigError, match="at least one"):
        BagMapDataset([], world / "map.tif", tmp_path)
