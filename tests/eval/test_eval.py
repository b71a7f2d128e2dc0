"""``bevloc eval`` and ``benchmarks/run_all.py``: the metric pieces on hand-made inputs, an end-to-end
evaluation on a tiny world with a random-init small checkpoint, resumability, and the report."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bevloc import _core
from bevloc.errors import ConfigError
from bevloc.eval.aggregate import Target, check_targets, read_targets, registration_stats, trajectory_stats
from bevloc.eval.config import EvalConfig
from bevloc.eval.metrics import coarse_hits, in_cell, recall_at_k
from bevloc.eval.runs import RegistrationSet, gt_at, read_registrations

ROOT = Path(__file__).resolve().parents[2]
TARGETS = ROOT / "tools" / "eval_targets.yaml"  #: the project's targets (outside the package)
needs_renderer = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")


# ---- metric pieces -------------------------------------------------------------------------------

def test_containment_is_half_open_so_an_edge_belongs_to_one_cell():
    centers = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert in_cell(np.array([[5.0, 0.0]]), centers, 10.0).tolist() == [[False, True]]
    assert in_cell(np.array([[-5.0, -5.0]]), centers, 10.0).tolist() == [[True, False]]
    assert in_cell(np.array([[15.0, 0.0]]), centers, 10.0).tolist() == [[False, False]]
    # the ground truth on the shared edge: a hit only through the cell that owns the edge
    assert coarse_hits(np.array([1.0, 0.0]), centers, 10.0, np.array([5.0, 0.0]), k_max=2).tolist() == [False, True]


def test_recall_curve_counts_uncovered_queries_apart():
    hits = [np.array([True, True, True]), np.array([False, True, True]), np.array([False, False, False]), None]
    r = recall_at_k(hits, 3)
    assert r.recall == {1: pytest.approx(1 / 3), 2: pytest.approx(2 / 3), 3: pytest.approx(2 / 3)}
    assert (r.queries, r.uncovered) == (4, 1)


def test_gt_interpolated_at_stamps_and_outside_the_span_masked():
    gt = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 10.0, -2.0, 0.0]])
    xy, inside = gt_at(np.array([0.25, 1.0, 1.5]), gt)
    assert inside.tolist() == [True, True, False]
    np.testing.assert_allclose(xy[:2], [[2.5, -0.5], [10.0, -2.0]])
    assert np.isnan(xy[2]).all()


def _write_csv(path: Path, rows: list[dict]) -> None:
    from bevloc.localize.outputs import CSV_FIELDS

    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def test_registrations_read_back_from_a_run_csv(tmp_path):
    rows = [
        {"stamp": 0.0, "reg_tried": 0, "reg_accepted": 0},
        {"stamp": 0.5, "reg_tried": 1, "reg_accepted": 1, "reg_status": "ok", "reg_x": 3.0, "reg_y": 4.0,
         "reg_cov_xx": 4.0, "reg_cov_xy": 0.0, "reg_cov_yy": 1.0},
        {"stamp": 0.6, "reg_tried": 1, "reg_accepted": 0, "reg_status": "gated", "reg_x": 99.0, "reg_y": 99.0},
        {"stamp": 9.0, "reg_tried": 1, "reg_accepted": 1, "reg_status": "ok", "reg_x": 0.0, "reg_y": 0.0},  # after the GT ends
    ]
    _write_csv(tmp_path / "trajectory.csv", rows)
    gt = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    regs = read_registrations(tmp_path / "trajectory.csv", gt)
    assert (regs.tried, regs.accepted, len(regs.xy)) == (3, 2, 1)
    np.testing.assert_allclose(regs.errors, [5.0])
    stats = registration_stats([regs], floor_m=0.0)
    assert stats["fine_rmse_m"] == pytest.approx(5.0) and stats["acceptance_rate"] == pytest.approx(2 / 3)
    assert stats["nees_mean"] == pytest.approx(3.0**2 / 4.0 + 4.0**2 / 1.0)


def test_a_registration_with_an_unobserved_axis_is_scored_along_the_other(tmp_path):
    rows = [{"stamp": 0.5, "reg_tried": 1, "reg_accepted": 1, "reg_status": "ok", "reg_x": 30.0, "reg_y": 2.0,
             "reg_cov_xx": 2500.0, "reg_cov_xy": 0.0, "reg_cov_yy": 4.0, "reg_unobserved_axes": 1}]
    _write_csv(tmp_path / "trajectory.csv", rows)
    regs = read_registrations(tmp_path / "trajectory.csv", np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]))
    assert regs.unobserved.tolist() == [1]
    stats = registration_stats([regs], floor_m=0.0)
    assert stats["nees_mean"] == pytest.approx(-2.0 * math.log(math.erfc(math.sqrt(1.0 / 2.0))))  # y: 2 m / 2 m, 1 dof


def test_nees_of_registrations_drawn_from_their_covariance_is_consistent():
    rng = np.random.default_rng(3)
    n = 4000
    cov = np.array([[4.0, 1.2], [1.2, 1.0]])
    gt = rng.uniform(0, 100, (n, 2))
    est = gt + rng.multivariate_normal([0, 0], cov, n)
    regs = RegistrationSet(n, n, np.arange(n, dtype=float), est, np.repeat(cov[None], n, axis=0), gt)
    s = registration_stats([regs], floor_m=1.0)
    assert s["nees_mean"] == pytest.approx(2.0, abs=0.1) and s["nees_inside_95"] == pytest.approx(0.95, abs=0.01)
    assert s["nees_fused_mean"] < s["nees_mean"]  # the fusion's floor makes it less confident
    assert s["fine_rmse_m"] == pytest.approx(math.sqrt(np.mean(np.sum((est - gt) ** 2, axis=1))))


def test_ape_pooled_over_trajectories_is_the_rmse_of_all_poses():
    a = {"ape_rmse": 1.0, "matched_poses": 100, "rpe_10m_rmse": 0.5, "rpe_100m_rmse": math.nan}
    b = {"ape_rmse": 3.0, "matched_poses": 300, "rpe_10m_rmse": 1.5, "rpe_100m_rmse": 2.0}
    t = trajectory_stats([a, b])
    assert t["ape_rmse_m"] == pytest.approx(math.sqrt((100 * 1 + 300 * 9) / 400))
    assert t["rpe_10m_rmse_m"] == pytest.approx(1.0) and t["rpe_100m_rmse_m"] == pytest.approx(2.0)


def test_targets_are_checked_with_their_bounds():
    world = {
        "recall": {"classical": {"recall": {"1": 0.1, "10": 0.3}}, "m": {"recall": {"1": 0.35, "10": 0.95}}},
        "registration": {"m": {"fine_rmse_m": 3.5, "nees_fused_mean": 2.2, "nees_fused_inside_95": 0.8}},
        "trajectory": {"odometry": {"first": {"ape_rmse_m": 50.0}}, "m": {"first": {"ape_rmse_m": 9.0}}},
    }
    t = check_targets(world, "semi", "first", read_targets(TARGETS))["m"]
    met = {k: v["met"] for k, v in t.items()}
    assert met == {"recall@1 / classical recall@1 >= 3": True, "recall@10 >= 0.9": True,
                   "APE (GPS first only) / odometry APE <= 0.2": True, "fine RMSE <= 3 m": False,
                   "NEES mean in [1, 4]": True, "NEES share inside the 95 % bound >= 0.9": False}
    assert t["recall@1 / classical recall@1 >= 3"]["value"] == pytest.approx(3.5)
    assert t["recall@10 >= 0.9"]["op"] == ">=" and t["NEES mean in [1, 4]"]["target"] == [1.0, 4.0]


def test_target_operators_come_from_the_spec_not_the_label():
    world = {"recall": {"m": {"recall": {"1": 0.5}}}, "registration": {"m": {"fine_rmse_m": 2.0}}}
    spec = (Target(label="anything >= 9", metric="fine_rmse_m", op="<=", bound=2.5),
            Target(label="r1", metric="recall@1", op="in", bound=(0.4, 0.6)),
            Target(label="missing", metric="nees_fused_mean", op=">=", bound=0.0))
    t = check_targets(world, "semi", "first", spec)["m"]
    assert t["anything >= 9"]["met"] and t["r1"]["met"] and not t["missing"]["met"]
    assert check_targets(world, "semi", "first", ())["m"] == {}


def test_bad_targets_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="op must be one of"):
        Target(label="x", metric="recall@1", op="<", bound=1.0)
    with pytest.raises(ConfigError, match=r"\[lo, hi\]"):
        Target(label="x", metric="recall@1", op="in", bound=1.0)
    bad = tmp_path / "t.yaml"
    bad.write_text("targets:\n  - {label: x, metric: recall@1, op: '>=', bound: 1, weight: 2}\n")
    with pytest.raises(ConfigError, match="weight"):
        read_targets(bad)
    with pytest.raises(ConfigError, match="no such file"):
        read_targets(tmp_path / "none.yaml")


def test_bad_configuration_is_refused(tmp_path):
    from bevloc.eval.cli import build_methods
    from bevloc.eval.data import read_worlds

    with pytest.raises(ConfigError, match="gps_mode"):
        EvalConfig(settings={"x": "sometimes"})
    with pytest.raises(ConfigError, match="max_frames"):
        EvalConfig(max_frames=0)
    with pytest.raises(ConfigError, match="--checkpoint"):
        build_methods([str(tmp_path / "none.pt")], default_model=False)
    with pytest.raises(ConfigError, match="nothing to evaluate"):
        build_methods([], default_model=False, classical=False)
    with pytest.raises(ConfigError, match="splits.json"):
        read_worlds(tmp_path)


# ---- end to end ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """A tiny world with one test trajectory and a held-out world (12 frames each)."""
    from bevloc.synth import preset
    from bevloc.synth.config import SplitConfig
    from bevloc.synth.pipeline import generate

    cfg = preset("small")
    cfg = replace(cfg, camera=replace(cfg.camera, width=160, height=120),
                  splits=SplitConfig(train=1, val=0, test=1, heldout_test=1, frames=12, test_frames=12))
    out = tmp_path_factory.mktemp("evalworld") / "w"
    generate(cfg, out, progress=False)
    return out


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch = pytest.importorskip("torch")  # the learned methods of bevloc eval need bevloc[train]

    from bevloc.models import ModelConfig
    from bevloc.models.model import BEVLocModel

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "random.safetensors"
    BEVLocModel(ModelConfig.small()).save(str(path))
    return path


@pytest.fixture(scope="module")
def evaluated(world, checkpoint, tmp_path_factory) -> Path:
    from bevloc.cli import main

    out = tmp_path_factory.mktemp("eval") / "out"
    rc = main(["eval", str(world), "--out", str(out), "--checkpoint", str(checkpoint), "--max-frames", "12",
               "--max-queries", "2", "--quiet", "--targets", str(TARGETS)])
    assert rc == 0
    return out


def _cell_scores_at_a_pose(matcher):
    """``classical_cell_scores`` of the BEV the robot would see 3.1 m, -2.2 m off the centre of a
    3 x 3-cell crop (the map chip there at heading 0.6 rad): (best, at_centre, the pose's cell)."""
    from bevloc.eval.coarse import classical_cell_scores
    from bevloc.maps.tiling import extract_cells, extract_chips

    m = matcher.map
    n = matcher.cfg.grid.shape[0]
    centre = m.pixel_to_world(np.array([[m.width / 2, m.height / 2]]))[0]
    pose = centre + np.array([3.1, -2.2])
    yaw = 0.6
    chip = extract_chips(m, pose[None], [yaw], n, chip_resolution=matcher.cell)
    colour = np.ascontiguousarray(chip.images[0][..., :3].transpose(2, 0, 1) / 255.0, dtype=np.float32)
    weight = np.ones((n, n), np.float32)
    cell_px = 107
    cells = extract_cells(m, centre, 3 * cell_px, cell_px)
    best, at_centre = classical_cell_scores(matcher, colour, weight, centre, yaw, cells.centers, cell_px * m.resolution)
    own = int(np.nonzero(in_cell(pose[None], cells.centers, cell_px * m.resolution)[0])[0][0])
    assert best.shape == at_centre.shape == (9,) and np.all(at_centre <= best + 1e-6)
    return best, at_centre, own


@needs_renderer
def test_classical_cell_score_peaks_in_the_cell_of_the_pose(world):
    from bevloc.maps import load_map
    from bevloc.matching.classical import ClassicalMatcher

    best, at_centre, own = _cell_scores_at_a_pose(ClassicalMatcher(load_map(world / "map.tif")))
    assert int(np.argmax(best)) == own and best[own] > 0.95
    assert at_centre[own] < best[own]  # the pose is 3.1 m, -2.2 m off the cell centre


@needs_renderer
def test_dense_cell_scores_peak_in_the_cell_of_the_pose(world):
    """The same for the dense mode's shipped networks (``eval.coarse.dense_recall``'s scores)."""
    from bevloc.localize.run import load_dense_model
    from bevloc.maps import load_map
    from bevloc.matching.dense import DenseMatcher

    best, _, own = _cell_scores_at_a_pose(DenseMatcher(load_map(world / "map.tif"), load_dense_model()))
    assert int(np.argmax(best)) == own


@needs_renderer
def test_eval_end_to_end_writes_every_table(evaluated):
    res = json.loads((evaluated / "results.json").read_text())
    assert set(res["worlds"]) == {"test", "heldout"}
    assert [m["name"] for m in res["methods"]] == ["classical", "bevloc", "ckpt-random"]  # bevloc: the shipped model
    for w in res["worlds"].values():
        assert set(w["recall"]) == {"bevloc", "ckpt-random", "classical", "classical (cell centre)"}
        for r in w["recall"].values():
            assert sorted(int(k) for k in r["recall"]) == list(range(1, 11)) and r["queries"] == 2
            v = [r["recall"][str(k)] for k in range(1, 11)]
            assert all(0.0 <= a <= b <= 1.0 for a, b in zip(v, v[1:]))
        for name in ("classical", "bevloc", "ckpt-random", "odometry"):
            for s in ("semi_open_loop", "gps_first_only"):
                assert w["trajectory"][name][s]["ape_rmse_m"] >= 0.0
        reg = w["registration"]["classical"]
        assert reg["registrations_tried"] >= reg["registrations_accepted"] >= 0
        run = w["runs"]["test_00"]["classical"]["semi_open_loop"]
        assert (evaluated / run["dir"] / "summary.json").is_file() and run["frames"] == 12
    assert "ckpt-random" in res["targets"]["test"] and "ckpt-random" in res["heldout_vs_test"]
    assert not res["skipped"]
    md = (evaluated / "results.md").read_text()
    for text in ("## test world", "## heldout world", "### Coarse recall", "R@1 (%)", "R@10 (%)", "fine RMSE (m)",
                 "APE gps_first_only (m)", "RPE/10 m semi_open_loop (m)", "NEES mean", "### Targets"):
        assert text in md, text
    for p in res["plots"]:
        assert (evaluated / p).stat().st_size > 1000, p
    assert {"plots/recall_test.png", "plots/nees_heldout.png", "plots/trajectory_test_test_00_gps_first_only.png",
            "plots/error_test_test_00_semi_open_loop.png"} <= set(res["plots"])


@needs_renderer
def test_second_run_reuses_every_run(evaluated, world, checkpoint, capsys):
    from bevloc.cli import main

    summaries = sorted(evaluated.glob("runs/**/summary.json"))
    assert len(summaries) == 12  # 2 worlds x 3 methods x 2 settings
    before = {p: p.stat().st_mtime_ns for p in summaries}
    rc = main(["eval", str(world), "--out", str(evaluated), "--checkpoint", str(checkpoint), "--max-frames", "12",
               "--max-queries", "2", "--quiet"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "test: 0 runs computed, 6 reused" in out and "| ckpt-random |" in out
    assert {p: p.stat().st_mtime_ns for p in summaries} == before


@needs_renderer
def test_a_run_made_with_other_settings_is_not_reused(evaluated, world, checkpoint, tmp_path):
    import shutil

    from bevloc.eval.config import Method
    from bevloc.eval.data import read_worlds
    from bevloc.eval.runs import ensure_run, run_dir

    w = read_worlds(world, ("test",))[0]
    d = tmp_path / "run"
    shutil.copytree(run_dir(evaluated, "test", "test_00", "classical", "gps_first_only"), d)
    summary, new = ensure_run(d, w.trajectories[0], w.map_tif, Method("classical"), None, "first", EvalConfig(max_frames=12))
    assert not new and summary["frames"] == 12
    summary, new = ensure_run(d, w.trajectories[0], w.map_tif, Method("classical"), None, "first", EvalConfig(max_frames=6))
    assert new and summary["frames"] == 6
    # a run made by other code (another fingerprint in its key) is not reused either
    key_file = d / "eval_key.json"
    key = json.loads(key_file.read_text())
    assert len(key["code"]) == 64 and key["config"]["fusion"]["gps_mode"] == "first"
    key_file.write_text(json.dumps({**key, "code": "0" * 64}))
    summary, new = ensure_run(d, w.trajectories[0], w.map_tif, Method("classical"), None, "first", EvalConfig(max_frames=6))
    assert new and json.loads(key_file.read_text()) == key


# ---- benchmark report ----------------------------------------------------------------------------

def _run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@needs_renderer
def test_run_all_quick_renders_benchmarks_and_readme(evaluated, world, checkpoint, tmp_path):
    mod = _run_all()
    canned = tmp_path / "bench.jsonl"
    canned.write_text(json.dumps({"bench": "bench_localize", "command": "python benchmarks/bench_localize.py",
                                  "result": {"fps_classical": 12.5, "fps_combined": 7.25, "realtime_factor": 1.25}}) + "\n"
                      + json.dumps({"bench": "bench_scan", "command": "python benchmarks/bench_scan.py", "error": "boom"}) + "\n")
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n## Results\n\n{mod.START}\nold\n{mod.END}\n\nrest\n")
    bm = tmp_path / "BENCHMARKS.md"
    rc = mod.main([str(world), "--quick", "--out", str(evaluated), "--checkpoint", str(checkpoint), "--bench-json", str(canned),
                   "--readme", str(readme), "--benchmarks-md", str(bm)])
    assert rc == 0
    text = bm.read_text()
    for s in ("## Speed", "### bench_localize", "| fps_classical | 12.5 |", "failed: boom", "cores", "numpy", "torch",
              "python benchmarks/run_all.py", "### test world", "R@10 (%)", "APE gps_first_only (m)"):
        assert s in text, s
    r = readme.read_text()
    assert "old" not in r and "rest" in r and "7.25 frames/s combined (the default), 12.5 classical" in r and "coarse recall@1" in r and "[BENCHMARKS.md]" in r
    readme.write_text("no markers\n")
    with pytest.raises(SystemExit, match="markers"):
        mod.main([str(world), "--quick", "--out", str(evaluated), "--bench-json", str(canned), "--eval-results",
                  str(evaluated / "results.json"), "--readme", str(readme), "--benchmarks-md", str(bm)])


def test_run_all_prints_paths_relative_to_the_checkout():
    # BENCHMARKS.md and the README name no folder of the machine that made them
    mod = _run_all()
    assert mod._shown(str(ROOT / "data" / "standard")) == os.path.join("data", "standard")
    assert mod._shown("/somewhere/else/standard") == os.path.relpath("/somewhere/else/standard", ROOT)
    assert mod._shown("--quick") == "--quick" and mod._shown("data/standard") == "data/standard"
    assert mod._rel([sys.executable, str(ROOT / "benchmarks" / "bench_vo.py"), "/x/data"]) == (
        f"python {os.path.join('benchmarks', 'bench_vo.py')} {os.path.relpath('/x/data', ROOT)}")


@needs_renderer
def test_validate_reports_the_whole_recall_curve(world, checkpoint):
    from bevloc.eval.coarse import _dataset, sample_config
    from bevloc.eval.data import read_worlds
    from bevloc.models.model import BEVLocModel
    from bevloc.train.samples import TrainSamples
    from bevloc.train.validate import ValidationConfig, validate

    model = BEVLocModel.from_checkpoint(str(checkpoint))
    w = read_worlds(world, ("test",))[0]
    ds = _dataset(w, world / ".cache-eval", sample_config(model.cfg, w.resolution, 3))
    m = validate(model, TrainSamples(ds, model.cfg), ValidationConfig(max_queries=2, fine_step_m=1.5))
    curve = [m[f"recall@{k}"] for k in range(1, 11)]
    assert all(isinstance(v, float) for v in m.values())  # the training log formats every value as a float
    assert all(0.0 <= a <= b <= 1.0 for a, b in zip(curve, curve[1:])) and curve[-1] == 1.0  # 9 cells: top 10 holds all


@needs_renderer
def test_a_failed_run_is_reported_and_left_out(evaluated, world, checkpoint, tmp_path, monkeypatch):
    import shutil

    from bevloc.errors import BevlocError
    from bevloc.eval import pipeline
    from bevloc.eval.cli import build_methods

    out = tmp_path / "out"
    shutil.copytree(evaluated, out)
    real = pipeline.ensure_run

    def flaky(out_dir, traj, map_tif, method, model, gps_mode, cfg):
        if method.name == "classical" and gps_mode == "first":
            raise BevlocError("no pose could be estimated")
        return real(out_dir, traj, map_tif, method, model, gps_mode, cfg)

    monkeypatch.setattr(pipeline, "ensure_run", flaky)
    methods, _ = build_methods([str(checkpoint)], default_model=False)
    res = pipeline.evaluate(world, out, methods, EvalConfig(max_frames=12, max_queries=2), ("test",), progress=False, log=lambda s: None)
    w = res["worlds"]["test"]
    assert w["failed_runs"] == ["test_00/classical/gps_first_only: no pose could be estimated"]
    assert w["trajectory"]["classical"]["gps_first_only"] == {}  # nothing to pool
    assert w["trajectory"]["odometry"]["gps_first_only"]["ape_rmse_m"] >= 0  # taken from the checkpoint's run
    assert "## Failed runs" in (out / "results.md").read_text()
