"""Where the synthetic world's land cover comes from: ``bevloc synth --landcover DIR|procedural``,
``$BEVLOC_LANDCOVER``, the project's shared data, else procedural; said and recorded."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bevloc import _core
from bevloc.errors import ConfigError
from bevloc.synth import preset
from bevloc.synth.landcover import ENV, resolve_landcover
from bevloc.synth.textures import load_naip_window

needs_renderer = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")


def _fake_naip(d: Path, years=(2016,)) -> list[Path]:
    """Tiny 4-band uint8 GeoTIFFs named like USDA NAIP tiles."""
    import rasterio
    from rasterio.transform import Affine

    d.mkdir(parents=True, exist_ok=True)
    out = []
    rng = np.random.default_rng(0)
    for y in years:
        p = d / f"m_0000001_ne_14_1_{y}0701.tif"
        a = rng.integers(40, 200, (4, 48, 48), dtype=np.uint8)
        with rasterio.open(p, "w", driver="GTiff", width=48, height=48, count=4, dtype="uint8", crs="EPSG:26914",
                           transform=Affine(5.0, 0.0, 500000.0, 0.0, -5.0, 5200000.0)) as ds:
            ds.write(a)
        out.append(p)
    return out


@pytest.fixture
def no_shared(monkeypatch, tmp_path):
    """As in a fresh clone or an installed wheel: no shared data, no variable set."""
    monkeypatch.setenv("BEVLOC_SHARED_DATA", str(tmp_path / "nothing-here"))
    monkeypatch.delenv(ENV, raising=False)


def test_without_any_data_it_is_procedural_and_says_so(no_shared):
    lc = resolve_landcover()
    assert lc.kind == "procedural" and lc.hag is None
    text = lc.describe()
    assert "procedural" in text and "--landcover" in text and ENV in text  # tells how to get real land cover


def test_explicit_choices_and_the_variable(no_shared, tmp_path, monkeypatch):
    (tile,) = _fake_naip(tmp_path / "geo" / "naip")
    for spec in (tmp_path / "geo", tmp_path / "geo" / "naip"):  # the data root or the tile folder
        lc = resolve_landcover(str(spec))
        assert lc.naip_dir == (tmp_path / "geo" / "naip").resolve() and lc.origin == "--landcover"
        assert lc.record()["kind"] == "naip" and lc.record()["naip_dir"] == str(lc.naip_dir)
    assert resolve_landcover("procedural").kind == "procedural"
    monkeypatch.setenv(ENV, str(tmp_path / "geo"))
    assert resolve_landcover().naip_dir == tile.parent.resolve() and resolve_landcover().origin == f"${ENV}"
    assert resolve_landcover("procedural").kind == "procedural"  # the option wins over the variable
    monkeypatch.setenv(ENV, "procedural")
    assert resolve_landcover().kind == "procedural"


def test_a_folder_without_tiles_is_an_error(no_shared, tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match="no such folder"):
        resolve_landcover(str(tmp_path / "missing"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no NAIP tiles"):
        resolve_landcover(str(tmp_path / "empty"))
    monkeypatch.setenv(ENV, str(tmp_path / "empty"))
    with pytest.raises(ConfigError, match=ENV):
        resolve_landcover()


def test_a_missing_year_takes_the_nearest(no_shared, tmp_path):
    _fake_naip(tmp_path / "naip", years=(2012, 2018))
    w = load_naip_window(2016, 200.0, 0, naip_dir=tmp_path / "naip")
    assert w.source == "m_0000001_ne_14_1_20180701.tif" and w.rgb.shape == (40, 40, 3)
    assert load_naip_window(2019, 200.0, 0, naip_dir=None).source == "procedural"


def test_synth_cli_rejects_a_bad_landcover_before_any_work(no_shared, tmp_path, capsys):
    from bevloc.cli import main

    assert main(["synth", str(tmp_path / "w"), "--landcover", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bevloc synth: error: --landcover") and not (tmp_path / "w" / "splits.json").exists()


@needs_renderer
def test_synth_says_and_records_its_land_cover(no_shared, tmp_path, capsys):
    from bevloc.cli import main

    assert main(["synth", str(tmp_path / "p"), "--frames", "2", "--no-progress"]) == 0
    assert "land cover: procedural" in capsys.readouterr().out
    doc = json.loads((tmp_path / "p" / "splits.json").read_text())
    assert doc["landcover"]["kind"] == "procedural" and doc["world"]["map"]["naip_ground"] == "procedural"


@needs_renderer
def test_generate_with_a_landcover_folder_uses_its_tiles(no_shared, tmp_path):
    from bevloc.synth.pipeline import generate

    _fake_naip(tmp_path / "naip", years=(2016, 2019))
    cfg = preset("small")
    cfg = replace(cfg, world=replace(cfg.world, landcover=str(tmp_path / "naip")),
                  camera=replace(cfg.camera, width=64, height=48), splits=replace(cfg.splits, frames=2))
    doc = json.loads(generate(cfg, tmp_path / "w", progress=False).read_text())
    assert doc["landcover"] == {"kind": "naip", "naip_dir": str((tmp_path / "naip").resolve()),
                                "crown_statistics": "default", "origin": "--landcover"}
    assert doc["world"]["map"]["naip_ground"] == "m_0000001_ne_14_1_20160701.tif"
    assert doc["world"]["map"]["naip_map"] == "m_0000001_ne_14_1_20190701.tif"
