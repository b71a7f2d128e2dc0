"""``bevloc localize --rerun``: the recording, read back with rerun's own dataframe API, and ``bevloc view``."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bevloc import _core
from bevloc.cli import main
from bevloc.trajectory import read_tum

pytestmark = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")
rr = pytest.importorskip("rerun", reason="bevloc[viz] (rerun-sdk) is not installed")
pytest.importorskip("datafusion", reason="rerun's dataframe API needs datafusion")


@pytest.fixture(scope="module")
def world(tiny_world) -> Path:
    return tiny_world(25)


def _bag(world: Path) -> Path:
    return sorted(world.glob("*.bag"))[0]


def _gt(world: Path) -> Path:
    return Path(str(_bag(world))[:-4] + ".gt.tum")


def _localize(world: Path, out: Path, *extra: str) -> int:
    return main(["localize", str(_bag(world)), "--map", str(world / "map.tif"), "--out", str(out), "--gps", "first",
                 "--volumes", "0", *extra])


class Recording:
    """One recording store, queried per entity with ``reader(index=..., contents=entity)``."""

    def __init__(self, path: Path) -> None:
        reader = rr.chunk.RrdReader(path)
        self.n_recordings, self.n_blueprints = len(reader.recordings()), len(reader.blueprints())
        self.store = reader.stream().collect()

    def table(self, entity: str, index: str | None = "frame"):
        return self.store.reader(index=index, contents=f"/{entity}").to_arrow_table()

    def column(self, entity: str, component: str, index: str | None = "frame") -> list:
        t = self.table(entity, index)
        return [v for v in t.column(f"/{entity}:{component}").to_pylist()]


def _stamps_s(table) -> np.ndarray:
    return table.column("stamp").cast("int64").to_numpy() / 1e9


def _csv(out: Path) -> list[dict]:
    with open(out / "trajectory.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def classical_run(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("rec_classical")
    rc = _localize(world, out, "--classical", "--gt", str(_gt(world)), "--rerun", str(out / "run.rrd"))
    assert rc == 0
    return out, Recording(out / "run.rrd")


def test_frame_entities_have_one_row_per_frame_at_the_bag_stamps(world, classical_run):
    from bevloc.io import BagReader

    out, rec = classical_run
    frames = list(BagReader(_bag(world)).frames())
    assert rec.n_recordings == 1 and rec.n_blueprints == 1  # the default layout travels with the data
    stamps = np.array([f.stamp for f in frames])
    for entity in ("camera/rgb", "camera/depth"):
        t = rec.table(entity)
        assert t.num_rows == len(frames) == 25, entity
        assert t.column("frame").to_pylist() == [f.index for f in frames]
        assert np.allclose(_stamps_s(t), stamps, atol=1e-6), entity
    online = read_tum(out / "trajectory_online.tum")  # one row per frame with an estimate
    for entity in ("map/estimate", "map/estimate/pose", "map/estimate/covariance", "map/odometry", "plots/estimate_sigma_m", "plots/error_m"):
        t = rec.table(entity)
        assert t.num_rows == len(online), entity
        assert np.allclose(_stamps_s(t), online[:, 0], atol=1e-6), entity
    # the estimate's track: each frame a segment from the previous position to this one, in map
    # coordinates relative to the map's lower-left corner
    props = rec.store.reader(index=None, contents="/__properties/**").to_arrow_table()
    e0, n0 = (float(np.ravel(props.column(f"property:bevloc:origin_{k}")[0].as_py())[0]) for k in ("easting", "northing"))
    seg = np.array([s[0] for s in rec.column("map/estimate", "LineStrips3D:strips")], dtype=np.float64)  # (N, 2, 3)
    assert seg.shape == (len(online), 2, 3)
    assert np.allclose(seg[:, 1, :2] + [e0, n0], online[:, 1:3], atol=0.05)
    assert np.allclose(seg[1:, 0], seg[:-1, 1])
    # images: the camera as JPEG of the bag's size, the depth every other pixel in millimetres
    cv2 = pytest.importorskip("cv2")
    jpg = np.frombuffer(bytes(rec.column("camera/rgb", "EncodedImage:blob")[0][0]), np.uint8)
    assert cv2.imdecode(jpg, cv2.IMREAD_COLOR).shape == frames[0].rgb.shape
    fmt = rec.column("camera/depth", "DepthImage:format")[3][0]
    assert (fmt["height"], fmt["width"]) == (frames[3].depth.shape[0] // 2, frames[3].depth.shape[1] // 2)
    buf = np.asarray(rec.column("camera/depth", "DepthImage:buffer")[3][0], dtype=np.uint8).view(np.uint16).reshape(fmt["height"], fmt["width"])
    want = np.nan_to_num(frames[3].depth[1::2, 1::2] * 1000.0, nan=0.0)
    assert np.allclose(buf, np.clip(want, 0, 65535), atol=1.0)


def test_registration_entities_have_one_row_per_registration(classical_run):
    out, rec = classical_run
    rows = [r for r in _csv(out) if r["reg_tried"] == "1"]
    assert len(rows) >= 5
    reg_stamps = np.array([float(r["stamp"]) for r in rows])
    for entity in ("log", "plots/accepted", "map/registrations"):
        t = rec.table(entity)
        assert t.num_rows == len(rows), entity
        assert np.allclose(_stamps_s(t), reg_stamps, atol=1e-6), entity
    accepted = [v[0] for v in rec.column("plots/accepted", "Scalars:scalars")]
    assert accepted == [float(r["reg_accepted"]) for r in rows]
    texts = [v[0] for v in rec.column("log", "TextLog:text")]
    assert all(r["reg_status"] in t for r, t in zip(rows, texts))
    scored = [r for r in rows if np.isfinite(float(r["reg_score"]))]
    assert np.allclose([v[0] for v in rec.column("plots/score", "Scalars:scalars")], [float(r["reg_score"]) for r in scored], atol=1e-4)
    # what was matched: one row per registration that scanned (classical: every one with enough coverage)
    scanned = [r for r in rows if "coverage" not in r["reg_status"]]
    from bevloc.matching.classical import ClassicalConfig

    cfg = ClassicalConfig()
    nx, ny, _ = cfg.grid.shape
    for entity in ("bev", "volume", "aerial", "aerial/registration", "aerial/covariance", "aerial/estimate"):
        t = rec.table(entity)
        assert t.num_rows == len(scanned) >= 1, entity
        assert np.allclose(_stamps_s(t), [float(r["stamp"]) for r in scanned], atol=1e-6), entity
    bev = rec.column("bev", "Image:format")
    assert all((f[0]["height"], f[0]["width"]) == (nx, ny) for f in bev)
    # the volume: (V, U) offsets of the scanned target, at most the full search window
    cell = cfg.grid.voxel_size[0]
    lo, hi = (2 * int(np.ceil(r / cell)) + 1 for r in (cfg.min_search_radius_m, cfg.search_radius_m))
    for f in rec.column("volume", "Image:format"):
        assert lo <= f[0]["height"] == f[0]["width"] <= hi
    # three covariance ellipses (1, 2, 3 sigma) around the registration's mean, in crop pixels
    ell = rec.column("aerial/covariance", "LineStrips2D:strips")
    mean = rec.column("aerial/registration", "Points2D:positions")
    for strips, m in zip(ell, mean):
        assert len(strips) == 3
        centre = np.asarray(strips[0], dtype=np.float64).mean(axis=0)
        assert np.allclose(centre, m[0], atol=0.5)


def test_static_map_and_ground_truth(world, classical_run):
    from bevloc.maps import load_map

    _, rec = classical_run
    m = load_map(world / "map.tif")
    verts = np.array(rec.column("map/aerial", "Mesh3D:vertex_positions", index=None)[0])
    assert np.allclose(verts[:, :2].max(axis=0), [m.width * m.resolution, m.height * m.resolution], atol=1e-3)
    assert np.allclose(verts[:, :2].min(axis=0), 0.0)
    tex = rec.column("map/aerial", "Mesh3D:albedo_texture_format", index=None)[0][0]
    assert (tex["height"], tex["width"]) == (m.height, m.width)
    gt = read_tum(_gt(world))
    strip = rec.column("map/ground_truth", "LineStrips3D:strips", index=None)[0][0]
    assert len(strip) == len(gt)


def test_learned_mode_records_the_pca_bev_and_the_fine_volume(world, tmp_path):
    from bevloc.models import ModelConfig
    from bevloc.models.model import BEVLocModel

    ckpt = tmp_path / "m.pt"
    model = BEVLocModel(ModelConfig.small())
    model.calibration = {"temperature": 0.03}
    model.save(str(ckpt))
    conf = tmp_path / "loc.yaml"
    conf.write_text("learned:\n  min_coverage: 0.0\n")  # the tiny camera covers about 1 % of the BEV
    out = tmp_path / "out"
    assert _localize(world, out, "--checkpoint", str(ckpt), "--config", str(conf), "--rerun", str(out / "run.rrd"), "--max-frames", "16") == 0
    rec = Recording(out / "run.rrd")
    assert rec.table("camera/rgb").num_rows == 16
    scanned = [r for r in _csv(out) if r["reg_tried"] == "1" and "coverage" not in r["reg_status"] and "no coarse" not in r["reg_status"]]
    assert len(scanned) >= 1
    g = model.cfg.ground.grid
    bev = rec.table("bev")
    assert bev.num_rows == len(scanned)
    f = bev.column("/bev:Image:format").to_pylist()[-1][0]
    assert (f["height"], f["width"], f["color_model"]) == (g.shape[0], g.shape[1], 2)  # RGB
    img = np.asarray(bev.column("/bev:Image:buffer").to_pylist()[-1][0], dtype=np.uint8).reshape(g.shape[0], g.shape[1], 3)
    assert img.std() > 0  # the principal components vary over the BEV
    vol = rec.column("volume", "Image:format")
    assert len(vol) == len(scanned) and vol[0][0]["height"] == vol[0][0]["width"] >= 3


def test_interrupted_run_leaves_a_readable_recording(world, tmp_path, monkeypatch):
    from bevloc.localize.localizer import Localizer

    step, calls = Localizer.step, []

    def interrupting(self, frame):
        if len(calls) == 10:
            raise KeyboardInterrupt
        calls.append(frame.stamp)
        return step(self, frame)

    monkeypatch.setattr(Localizer, "step", interrupting)
    rc = _localize(world, tmp_path, "--classical", "--rerun", str(tmp_path / "run.rrd"))
    assert rc == 130
    assert [p.name for p in tmp_path.glob("*.rrd*")] == ["run.rrd"]  # renamed; no temporary left
    rec = Recording(tmp_path / "run.rrd")
    assert rec.table("camera/rgb").num_rows == 10


def test_without_rerun_nothing_is_imported_or_written(world, tmp_path):
    code = ("import sys; from bevloc.cli import main; "
            f"rc = main(['localize', '--classical', {str(_bag(world))!r}, '--map', {str(world / 'map.tif')!r}, "
            f"'--out', {str(tmp_path)!r}, '--max-frames', '6', '--volumes', '0']); "
            "print(rc, 'rerun' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split()[-2:] == ["0", "False"]
    assert not list(tmp_path.glob("*.rrd*"))


def test_missing_rerun_is_a_clear_error(world, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    assert _localize(world, tmp_path, "--classical", "--rerun", str(tmp_path / "run.rrd")) == 2
    err = capsys.readouterr().err
    assert "--rerun needs the rerun SDK" in err and "bevloc[viz]" in err
    assert not (tmp_path / "summary.json").exists()


def test_view_errors(tmp_path, monkeypatch, capsys):
    assert main(["view", str(tmp_path / "none.rrd")]) == 2
    assert "no such recording" in capsys.readouterr().err
    (tmp_path / "r.rrd").write_bytes(b"")
    if sys.platform.startswith("linux"):
        monkeypatch.delenv("DISPLAY", raising=False)
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        assert main(["view", str(tmp_path / "r.rrd")]) == 2
        assert "--web" in capsys.readouterr().err
    from bevloc.viewer import viewer_command

    cmd = viewer_command(tmp_path / "r.rrd", web=True, port=9123)
    assert Path(cmd[0]).is_file() and cmd[cmd.index("--bind") + 1] == "127.0.0.1" and "9123" in cmd
    monkeypatch.setitem(sys.modules, "rerun_cli", None)
    assert main(["view", str(tmp_path / "r.rrd"), "--web"]) == 2
    assert "bevloc[viz]" in capsys.readouterr().err


def test_summary_is_unchanged_by_recording(world, classical_run, tmp_path):
    out, _ = classical_run
    assert _localize(world, tmp_path, "--classical", "--gt", str(_gt(world))) == 0
    a, b = json.loads((out / "summary.json").read_text()), json.loads((tmp_path / "summary.json").read_text())
    assert a["frames"] == b["frames"] and a["fusion"] == b["fusion"]
    assert np.allclose(read_tum(out / "trajectory.tum"), read_tum(tmp_path / "trajectory.tum"))
