"""``bevloc.config``: (de)serialisation, overrides, and the named localizer presets."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from bevloc.config import from_dict, merge_overrides, preset_names, read_overrides, read_preset, to_dict
from bevloc.errors import ConfigError
from bevloc.localize.localizer import LocalizerConfig, load_localizer_config

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "python" / "bevloc"


def test_the_three_presets_are_shipped_and_load():
    assert preset_names() == ("default", "fast", "paper")
    for name in preset_names():
        cfg = load_localizer_config(preset=name)
        assert isinstance(cfg, LocalizerConfig)
        assert from_dict(LocalizerConfig, to_dict(cfg), "config") == cfg


def test_default_preset_is_the_defaults():
    assert read_preset("default") == {}
    assert load_localizer_config(preset="default") == LocalizerConfig()


def test_paper_preset_is_the_papers_method():
    cfg = load_localizer_config(preset="paper")
    lc, fc = cfg.learned, cfg.fusion
    assert (lc.coarse, lc.fine_mode, lc.yaw_mode, lc.yaw_factor) == ("always", "chips", "test", False)
    assert lc.yaw_range_deg == 20.0 and lc.ridge_ratio == 0.0 and not lc.reject_edge_peak
    assert (lc.top_k, lc.top3_mass, lc.fine_step_m) == (3, 0.7, 1.0)
    assert fc.confirm_travel_m == 0.0 and fc.gate_probability is None and fc.robust_kernel is None
    assert fc.registration_rate_hz == 5.0 and fc.gps_mode == "every:10"


def test_fast_preset_registers_less():
    cfg, base = load_localizer_config(preset="fast"), LocalizerConfig()
    assert cfg.fusion.registration_rate_hz < base.fusion.registration_rate_hz
    assert len(cfg.learned.yaw_offsets()) < len(base.learned.yaw_offsets())


def test_unknown_preset_is_an_error_listing_the_names():
    with pytest.raises(ConfigError, match="unknown preset 'papr'; choose one of default, fast, paper"):
        load_localizer_config(preset="papr")


def test_config_file_applies_on_top_of_the_preset(tmp_path):
    f = tmp_path / "over.yaml"
    f.write_text("learned: {top_k: 5}\nfusion: {registration_rate_hz: 1.0}\n")
    cfg = load_localizer_config(f, preset="paper")
    paper = load_localizer_config(preset="paper")
    assert cfg == replace(paper, learned=replace(paper.learned, top_k=5), fusion=replace(paper.fusion, registration_rate_hz=1.0))
    j = tmp_path / "over.json"
    j.write_text(json.dumps({"fusion": {"gps_mode": "first"}}))
    assert load_localizer_config(j).fusion.gps_mode == "first"


def test_overrides_name_unknown_fields(tmp_path):
    with pytest.raises(ConfigError, match="unknown field 'learned.top_kk'"):
        merge_overrides(to_dict(LocalizerConfig()), {"learned": {"top_kk": 1}})
    with pytest.raises(ConfigError, match=r"unknown field\(s\) \['x'\]"):
        from_dict(LocalizerConfig, {"x": 1})
    bad = tmp_path / "list.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        read_overrides(bad)
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(ConfigError, match="not valid JSON"):
        read_overrides(broken)
    with pytest.raises(ConfigError, match="no such file"):
        read_overrides(tmp_path / "none.yaml")


def test_localize_cli_refuses_an_unknown_preset(tmp_path):
    r = subprocess.run([sys.executable, "-m", "bevloc", "localize", "x.bag", "--map", "m.tif", "--out", str(tmp_path / "o"),
                        "--preset", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "invalid choice: 'nope'" in r.stderr and "'paper'" in r.stderr


def _imports(path: Path) -> list[str]:
    """Absolute names of every module ``path`` imports (function-level imports included)."""
    pkg = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.rsplit(".", node.level - 1)[0] if node.level > 1 else pkg
                out.append(f"{base}.{node.module}" if node.module else base)
            else:
                out.append(node.module or "")
    return out


def test_config_module_is_base_layer():
    bevloc_imports = [m for m in _imports(PACKAGE / "config.py") if m.startswith("bevloc")]
    assert bevloc_imports == ["bevloc.errors"]


def test_the_package_imports_no_test_oracle():
    """The tests' numpy oracles (``tests/reference``, imported as ``reference``) and the fusion
    simulator stay out of the package. ``bevloc.reference`` (the classical mode in numpy/OpenCV,
    what ``benchmarks/bench_reference.py`` times the pipeline against) is imported by no module of
    the package outside itself."""
    for path in PACKAGE.rglob("*.py"):
        own = (PACKAGE / "reference") in path.parents
        for m in _imports(path):
            assert not m.startswith(("reference", "bevloc.fusion.simulate")), (path, m)
            assert own or not m.startswith("bevloc.reference"), (path, m)
    assert not (PACKAGE / "fusion" / "simulate.py").exists()
