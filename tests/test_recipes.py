"""Every recipe file in the repository parses into the configuration it is written for: the
training recipes (``configs/``, ``tools/experiments/train/``) into a ``RunConfig``, the dense
mode's (``configs/dense.yaml``) into a ``DenseTrainConfig``, the localization experiments
(``tools/experiments/localize/``) into a ``LocalizerConfig``."""

from pathlib import Path

import pytest

from bevloc.config import read_overrides
from bevloc.localize.localizer import load_localizer_config

ROOT = Path(__file__).resolve().parents[1]
DENSE = [ROOT / "configs" / "dense.yaml"]
TRAIN = sorted({*ROOT.glob("configs/*.yaml"), *ROOT.glob("tools/experiments/train/*.yaml")} - set(DENSE))
LOCALIZE = sorted(ROOT.glob("tools/experiments/localize/*.yaml"))


@pytest.mark.parametrize("path", TRAIN, ids=lambda p: str(p.relative_to(ROOT)))
def test_training_recipe_parses(path):
    pytest.importorskip("torch")
    from bevloc.train.run import build_config

    cfg = build_config("small", read_overrides(str(path)))
    if cfg.train.init_from:
        assert (ROOT / cfg.train.init_from).is_file(), cfg.train.init_from  # relative to the repository root


@pytest.mark.parametrize("path", DENSE, ids=lambda p: str(p.relative_to(ROOT)))
def test_dense_recipe_parses(path):
    pytest.importorskip("torch")
    from bevloc.config import from_dict, merge_overrides, to_dict
    from bevloc.train.dense import DenseTrainConfig

    cfg = from_dict(DenseTrainConfig, merge_overrides(to_dict(DenseTrainConfig()), read_overrides(str(path))), "config")
    assert cfg.steps == 600 and cfg.net.dim == 16  # the shipped dense model's (README, Training)


@pytest.mark.parametrize("path", LOCALIZE, ids=lambda p: p.name)
def test_localize_experiment_parses(path):
    load_localizer_config(str(path))


def test_there_are_recipes():
    assert TRAIN and LOCALIZE
