"""The ONNX export and backend: the embeddings of the torch networks (within 1e-4), the same
trajectory (within 1 cm), and the learned localization without torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bevloc import _core

pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "python")}
needs_renderer = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")
TOL = 1e-4


def _frame(seed: int, h: int = 120, w: int = 160):
    """A camera frame looking forward over uneven ground: rgb uint8, depth float32 m, K, T_base_cam."""
    import cv2

    rng = np.random.default_rng(seed)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (0, 0), 1.5)
    depth = rng.uniform(1.0, 25.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.1] = np.nan
    K = np.array([[0.8 * w, 0, w / 2], [0, 0.8 * w, h / 2], [0, 0, 1]], dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical -> FLU
    T[:3, 3] = [0.2, 0.0, 1.2]
    return rgb, depth, K, T


@pytest.fixture(scope="module")
def default_backends():
    pytest.importorskip("torch")
    from bevloc.backends import load_backend

    return load_backend(None, "torch"), load_backend(None, "onnx")


def _compare_all(t, o, seed: int = 0) -> dict[str, float]:
    """Max abs differences torch vs onnx of every backend call on the same inputs."""
    rng = np.random.default_rng(seed)
    diffs = {}
    frames = [_frame(seed + k) for k in range(t.cfg.ground.frames)]
    bt, bo = [], []
    for rgb, depth, K, T in frames:
        (b1, occ1), (b2, occ2) = t.frame_bev(rgb, depth, K, T), o.frame_bev(rgb, depth, K, T)
        assert b1.dtype == b2.dtype == np.float32 and b1.shape == b2.shape
        assert np.array_equal(occ1, occ2) and occ1.any()
        diffs["frame_bev"] = max(diffs.get("frame_bev", 0.0), float(np.abs(b1 - b2).max()))
        bt.append(b1)
        bo.append(b2)
    poses = np.cumsum(rng.normal(0, [0.5, 0.2, 0.05], (2, len(frames), 3)), axis=1)
    bevs = np.stack([np.stack(bt), np.stack(bt)[::-1]])  # two windows: a batch of 2
    e1, e2 = t.encode_ground(bevs, poses), o.encode_ground(bevs, poses)
    assert e1.shape == e2.shape == (2, t.cfg.ground.embedding_dim)
    diffs["encode_ground"] = float(np.abs(e1 - e2).max())
    diffs["ground_from_onnx_bevs"] = float(np.abs(t.encode_ground(np.stack(bo)[None], poses[:1]) - e1[:1]).max())
    for n, side in ((1, t.cfg.coarse.chip_px), (7, t.cfg.coarse.chip_px + 7), (3, t.cfg.coarse.chip_px - 5)):
        cells = rng.random((n, 3, side, side), dtype=np.float32)
        diffs[f"coarse_{n}x{side}"] = float(np.abs(t.encode_coarse(cells) - o.encode_coarse(cells)).max())
    for n in (1, 2, 300):  # the matcher batches up to chip_batch (256) chips
        chips = rng.random((n, 3, t.cfg.fine.chip_px, t.cfg.fine.chip_px), dtype=np.float32)
        diffs[f"fine_{n}"] = float(np.abs(t.encode_fine(chips) - o.encode_fine(chips)).max())
    assert o.encode_fine(np.zeros((0, 3, 8, 8), np.float32)).shape == (0, t.cfg.fine.embedding_dim)
    return diffs


def test_shipped_onnx_matches_torch(default_backends):
    t, o = default_backends
    diffs = _compare_all(t, o)
    print("max abs diff torch vs onnx:", json.dumps(diffs))
    assert max(diffs.values()) <= TOL, diffs
    assert o.calibration == t.calibration and o.calibration["temperature"] > 0
    assert o.cfg == t.cfg


def test_export_of_a_fresh_model(tmp_path):
    torch = pytest.importorskip("torch")
    from bevloc.backends.onnx_backend import OnnxBackend
    from bevloc.backends.torch_backend import TorchBackend
    from bevloc.cli import main
    from bevloc.models import ModelConfig
    from bevloc.models.model import BEVLocModel

    torch.manual_seed(3)
    model = BEVLocModel(ModelConfig.small())
    with torch.no_grad():  # non-trivial BN statistics, so the export must carry them
        for mod in model.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.uniform_(-0.2, 0.2)
                mod.running_var.uniform_(0.5, 2.0)
    model.calibration = {"temperature": 0.07}
    ckpt = tmp_path / "m.safetensors"
    model.save(str(ckpt))
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "m.onnx")]) == 0
    manifest = json.loads((tmp_path / "m.onnx" / "manifest.json").read_text())
    assert manifest["opset"] == 18 and set(manifest["graphs"]) == {"ground_image", "ground_bev", "coarse", "fine"}
    o = OnnxBackend(tmp_path / "m.onnx")
    assert o.calibration == {"temperature": 0.07}
    diffs = _compare_all(TorchBackend(BEVLocModel.from_checkpoint(str(ckpt))), o, seed=5)
    assert max(diffs.values()) <= TOL, diffs
    # re-exporting replaces the folder; a damaged graph is refused by its checksum
    assert main(["export", "--checkpoint", str(ckpt), "--onnx", str(tmp_path / "m.onnx")]) == 0
    with (tmp_path / "m.onnx" / "fine.onnx").open("ab") as f:
        f.write(b"\0")
    from bevloc.errors import CheckpointError

    with pytest.raises(CheckpointError, match="sha256"):
        OnnxBackend(tmp_path / "m.onnx")


def test_backend_choice_errors(tmp_path):
    from bevloc.backends import load_backend
    from bevloc.errors import CheckpointError, ConfigError
    from bevloc.models import DEFAULT_CHECKPOINT, DEFAULT_ONNX

    assert load_backend(DEFAULT_ONNX, "auto").name == "onnx"  # an export always runs on onnx
    with pytest.raises(CheckpointError, match="bevloc export --checkpoint"):
        load_backend(DEFAULT_CHECKPOINT, "onnx")
    with pytest.raises(CheckpointError, match="not an ONNX export|no such file"):
        load_backend(tmp_path, "onnx")
    with pytest.raises(ConfigError, match="--backend"):
        load_backend(None, "tensorflow")  # type: ignore[arg-type]
    pytest.importorskip("torch")
    with pytest.raises(CheckpointError, match="ONNX export"):
        load_backend(DEFAULT_ONNX, "torch")


def test_dense_fine_mode_needs_torch():
    from bevloc.backends import load_backend
    from bevloc.errors import ConfigError
    from bevloc.maps import AerialMap
    from bevloc.matching.learned import LearnedConfig, LearnedMatcher

    m = AerialMap(image=np.zeros((300, 300, 3), np.uint8), resolution=0.3, top_left=(0.0, 90.0))
    with pytest.raises(ConfigError, match="dense.*torch backend"):
        LearnedMatcher(m, load_backend(None, "onnx"), LearnedConfig(fine_mode="dense"))


_NO_TORCH = "import sys; sys.modules['torch'] = None  # import torch now raises ImportError\n"


def test_localization_modules_do_not_import_torch():
    code = ("import sys, bevloc, bevloc.localize, bevloc.localize.run, bevloc.matching.learned, bevloc.backends.onnx_backend\n"
            "import bevloc.maps, bevloc.fusion, bevloc.io\n"
            "from bevloc.cli import build_parser; build_parser()\n"
            "from bevloc.backends import load_backend; load_backend(None, 'onnx')\n"
            "import bevloc.matching.dense, bevloc.backends.dense_onnx\n"
            "from bevloc.localize.run import load_dense_model; load_dense_model(None)\n"
            "from bevloc.localize.localizer import LocalizerConfig, load_localizer_config\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'timm', 'torchvision'))\n"
            "assert not bad, bad[:3]\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr


def test_commands_that_need_torch_say_so(tmp_path):
    code = _NO_TORCH + ("from bevloc.cli import main\n"
                        "from bevloc.models import DEFAULT_CHECKPOINT\n"
                        f"assert main(['export', '--checkpoint', str(DEFAULT_CHECKPOINT), '--onnx', {str(tmp_path / 'x')!r}]) == 2\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "pip install 'bevloc[train]'" in r.stderr and "Traceback" not in r.stderr


@needs_renderer
def test_localize_without_torch(tiny_world, tmp_path):
    """With torch unimportable, ``bevloc localize --mode learned`` (auto) runs on ONNX Runtime;
    ``--backend torch`` fails with a clear error; the default mode (combined) runs the shipped dense model
    on ONNX Runtime."""
    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    out = tmp_path / "o"
    code = _NO_TORCH + (
        "from bevloc.cli import main\n"
        f"rc = main(['localize', {str(bag)!r}, '--map', {str(world / 'map.tif')!r}, '--out', {str(out)!r}, '--gps', 'first',"
        " '--volumes', '1', '--mode', 'learned'])\n"
        "assert rc == 0, rc\n"
        f"assert main(['localize', {str(bag)!r}, '--map', {str(world / 'map.tif')!r}, '--out', {str(tmp_path / 'x')!r},"
        " '--mode', 'learned', '--backend', 'torch']) == 2\n"
        f"assert main(['localize', {str(bag)!r}, '--map', {str(world / 'map.tif')!r}, '--out', {str(tmp_path / 'd')!r}, '--gps', 'first',"
        " '--volumes', '1']) == 0\n"  # the default mode: combined, the shipped dense model on ONNX Runtime
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "onnx backend" in r.stdout and "torch is not installed" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "learned" and summary["frames"] == 25 and summary["fusion"]["registrations"] >= 1
    dense = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert dense["mode"] == "combined" and dense["frames"] == 25 and dense["fusion"]["registrations"] >= 1
    sources = {row.split(",")[1] for row in (tmp_path / "d" / "registrations.csv").read_text().splitlines()[1:]}
    assert sources == {"classical", "dense"}


@needs_renderer
def test_onnx_and_torch_give_the_same_trajectory(tiny_world, tmp_path, default_backends):
    from bevloc.trajectory import read_tum
    from bevloc.localize.run import localize_bag

    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    runs = {}
    for b in default_backends:
        out = tmp_path / b.name
        localize_bag(bag, world / "map.tif", out, model=b, volumes=0, progress=False)
        runs[b.name] = out
    for name in ("trajectory.tum", "trajectory_online.tum"):
        a, o = read_tum(runs["torch"] / name), read_tum(runs["onnx"] / name)
        assert a.shape == o.shape and len(a) == 25
        assert np.array_equal(a[:, 0], o[:, 0])
        d = float(np.abs(a[:, 1:3] - o[:, 1:3]).max())
        print(f"{name}: max position difference torch vs onnx {d:.2e} m")
        assert d <= 0.01
    st = [json.loads((runs[k] / "summary.json").read_text())["fusion"] for k in ("torch", "onnx")]
    assert st[0]["registrations"] == st[1]["registrations"] >= 1
