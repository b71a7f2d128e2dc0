"""Checkpoints cannot run code: every loader that takes a model path refuses a pickle whose
``__reduce__`` would create a file, with a CheckpointError, and the file never appears."""

from __future__ import annotations

import json
import pickle
from dataclasses import replace
from pathlib import Path

import pytest

from bevloc.cli import main
from bevloc.errors import CheckpointError


class _Evil:
    """Unpickling this calls ``open(marker, "w")``: the file appearing proves code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _evil_files(tmp_path: Path) -> tuple[list[Path], Path]:
    """A raw pickle and (with torch) a ``torch.save`` archive, both planting ``marker``."""
    marker = tmp_path / "PWNED"
    raw = tmp_path / "evil_raw.safetensors"
    raw.write_bytes(pickle.dumps({"format": "bevloc-checkpoint", "version": 1, "model": _Evil(marker)}, protocol=4))
    files = [raw]
    try:
        import torch
    except ImportError:
        return files, marker
    zipped = tmp_path / "evil_torch.pt"
    torch.save({"format": "bevloc-checkpoint", "version": 1, "model": _Evil(marker)}, zipped)
    files.append(zipped)
    return files, marker


def test_the_evil_pickle_is_live(tmp_path):
    """Guard against a vacuous test: unpickling the file does create the marker."""
    files, marker = _evil_files(tmp_path)
    pickle.loads(files[0].read_bytes())
    assert marker.is_file()


def _refused(capsys, argv: list[str], marker: Path) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert not marker.exists(), "the pickle ran"
    return err


@pytest.mark.parametrize("backend", ["auto", "torch", "onnx"])
def test_localize_refuses_a_pickle(tmp_path, capsys, backend):
    files, marker = _evil_files(tmp_path)
    if backend == "torch":
        pytest.importorskip("torch")
    for f in files:
        # the model is loaded before the bag is opened: no bag or map is needed to reach the loader
        err = _refused(capsys, ["localize", str(tmp_path / "none.bag"), "--map", str(tmp_path / "none.tif"), "--out",
                                str(tmp_path / "o"), "--checkpoint", str(f), "--backend", backend], marker)
        assert "pickled" in err and "bevloc convert --trust-pickle" in err and str(f) in err


def test_the_library_loaders_refuse_a_pickle(tmp_path):
    from bevloc.backends import load_backend
    from bevloc.models.checkpoint import read_checkpoint_meta

    files, marker = _evil_files(tmp_path)
    for f in files:
        with pytest.raises(CheckpointError, match="pickled"):
            read_checkpoint_meta(f)
        with pytest.raises(CheckpointError, match="pickled"):
            load_backend(f, "onnx")
    torch = pytest.importorskip("torch")
    from bevloc.models.checkpoint import load_checkpoint
    from bevloc.models.model import BEVLocModel

    for f in files:
        for fn in (load_checkpoint, lambda p: BEVLocModel.from_checkpoint(str(p)), lambda p: load_backend(p, "torch")):
            with pytest.raises(CheckpointError, match="pickled"):
                fn(f)
    assert not marker.exists()
    del torch


def test_eval_refuses_a_pickle(tmp_path, capsys):
    pytest.importorskip("torch")
    files, marker = _evil_files(tmp_path)
    for f in files:
        err = _refused(capsys, ["eval", str(tmp_path / "no-data"), "--out", str(tmp_path / "e"), "--checkpoint", str(f),
                                "--no-classical", "--no-default-model", "--quiet"], marker)
        assert "pickled" in err


def test_export_refuses_a_pickle(tmp_path, capsys):
    pytest.importorskip("torch")
    files, marker = _evil_files(tmp_path)
    for f in files:
        err = _refused(capsys, ["export", "--checkpoint", str(f), "--onnx", str(tmp_path / "x.onnx")], marker)
        assert "pickled" in err
        run = tmp_path / f"run-{f.stem}"
        run.mkdir()
        (run / "config.json").write_text("{}")
        (run / "checkpoint.safetensors").write_bytes(f.read_bytes())
        err = _refused(capsys, ["export", str(run), "--out", str(tmp_path / "m.safetensors")], marker)
        assert "pickled" in err
        (run / "checkpoint.safetensors").unlink()
        (run / "checkpoint.pt").write_bytes(f.read_bytes())  # a legacy run folder
        err = _refused(capsys, ["export", str(run), "--out", str(tmp_path / "m.safetensors")], marker)
        assert "pickled" in err and "bevloc convert" in err
    assert not (tmp_path / "x.onnx").exists() and not (tmp_path / "m.safetensors").exists()


@pytest.fixture(scope="module")
def train_world(tmp_path_factory) -> Path:
    from bevloc.synth import preset
    from bevloc.synth.pipeline import generate

    out = tmp_path_factory.mktemp("safety") / "w"
    cfg = preset("small")
    cfg = replace(cfg, camera=replace(cfg.camera, width=64, height=48), world=replace(cfg.world, size=300.0),
                  splits=replace(cfg.splits, frames=12, train=1, val=1))
    generate(cfg, out, progress=False)
    return out


TINY = {  # tests/test_train.py's tiny run
    "model": {
        "ground": {"backbone": {"out_channels": 8}, "grid": {"voxel_size": [0.3, 0.3, 3.0], "shape": [32, 32, 2], "origin": None},
                   "frames": 2, "bev_width": 8, "bev_out": 8, "embedding_dim": 8, "head_grid": 2},
        "coarse": {"backbone": {"out_channels": 8}, "embedding_dim": 8, "chip_px": 16, "head_grid": 2},
        "fine": {"backbone": {"out_channels": 8}, "embedding_dim": 8, "chip_px": 16, "head_grid": 2},
    },
    "train": {"steps": 4, "batch_size": 1, "warmup_steps": 1, "val_queries": 2, "num_workers": 0},
    "cells_per_axis": 3,
}


def test_train_resume_refuses_a_pickle(tmp_path, capsys, train_world):
    pytest.importorskip("torch")
    from bevloc import _core

    if not hasattr(_core, "Scene"):
        pytest.skip("the synthetic-world renderer is not built")
    files, marker = _evil_files(tmp_path)
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY))
    for f in files:
        for name in ("checkpoint.safetensors", "checkpoint.pt"):
            run = tmp_path / f"run-{f.stem}-{name}"
            run.mkdir()
            (run / name).write_bytes(f.read_bytes())
            err = _refused(capsys, ["train", str(train_world), "--out", str(run), "--config", str(cfg), "--resume", "--steps", "1",
                                    "--no-progress"], marker)
            assert "pickled" in err and "bevloc convert --trust-pickle" in err


def test_convert_needs_trust_and_converts(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from bevloc.models import ModelConfig
    from bevloc.models.model import BEVLocModel

    files, marker = _evil_files(tmp_path)
    err = _refused(capsys, ["convert", str(files[0]), str(tmp_path / "new.safetensors")], marker)
    assert "--trust-pickle" in err
    # a genuine version-1 checkpoint (what torch.save wrote before) converts with every entry kept
    model = BEVLocModel(ModelConfig.small())
    from bevloc.config import to_dict

    old = tmp_path / "old.pt"
    torch.save({"format": "bevloc-checkpoint", "version": 1, "config": to_dict(model.cfg), "model": model.state_dict(),
                "calibration": {"temperature": 0.03}, "training": {"trained_steps": 5}}, old)
    assert main(["convert", "--trust-pickle", str(old), str(tmp_path / "new.safetensors")]) == 0
    again = BEVLocModel.from_checkpoint(str(tmp_path / "new.safetensors"))
    assert again.calibration == {"temperature": 0.03}
    for (k, a), (_, b) in zip(model.state_dict().items(), again.state_dict().items()):
        assert torch.equal(a, b), k
