"""``localize_bag``: stream a bag through a ``Localizer`` and write the outputs of ``bevloc localize``.

The setup (map, CRS, ground truth, reader, localizer) and the end of the run (smoothing, metrics,
picture, summary) are here; the frame loop is ``stream.stream_frames``.

The CLI and ``bevloc eval`` both call this, so the numbers of an evaluation are those of the command
a user runs. See ``outputs`` for the files written and when.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import write_json_atomic
from .._paths import output_dir
from ..backends import load_backend
from ..errors import CheckpointError, ConfigError, TopicNotFoundError
from ..io import BagReader, TopicConfig
from ..io.topics import format_topic_table
from ..maps import AerialMap, load_map
from ..trajectory import odom_in_world, read_tum, registration_integrity, trajectory_errors
from .localizer import Localizer, LocalizerConfig
from .outputs import TrajectoryWriter, convert_rows, finalize_registrations, write_registrations, write_trajectory_tum
from .plots import plot_trajectory
from .recording import open_recorder
from .stream import StreamResult, loop_stages_ms, prefetch_frames_for, stream_frames

__all__ = ["localize_bag", "load_model_for"]


def _check_explicit_topics(bag: str, given: dict[str, str | None], reader) -> None:
    """A topic named on the command line must exist: no silent auto-detected substitute."""
    for role, name in given.items():
        if name is not None and getattr(reader.topics, role) != name:
            raise TopicNotFoundError(f"{bag}: {role} topic {name!r} is not in the bag; its topics are:\n{format_topic_table(reader.topics.types)}")


def _initial_pose_in_working_crs(cfg: Any, m: Any) -> Any:
    """``cfg`` with the user's initial position / heading (given in the map file's CRS) moved into
    the map's working CRS; unchanged when the map was not reprojected."""
    f = cfg.fusion
    if not m.reprojected or (f.initial_position is None and f.initial_yaw is None):
        return cfg
    conv = m.from_crs()
    if f.initial_position is not None:
        xy0 = np.asarray([f.initial_position], np.float64)
    else:  # a heading alone: convert it at the map's centre
        b = m.to_crs().points(np.array([[(m.bounds[0] + m.bounds[2]) / 2, (m.bounds[1] + m.bounds[3]) / 2]]))
        xy0 = b
    xy, yaw = conv.poses(xy0, np.array([f.initial_yaw or 0.0]))
    changes: dict[str, Any] = {}
    if f.initial_position is not None:
        changes["initial_position"] = (float(xy[0, 0]), float(xy[0, 1]))
    if f.initial_yaw is not None:
        changes["initial_yaw"] = float(yaw[0])
    return dataclasses.replace(cfg, fusion=dataclasses.replace(f, **changes))


def _ground_truth_in_working_crs(g: np.ndarray, m: Any, path: Any, gt_crs: Any) -> np.ndarray:
    """Ground-truth rows (stamp, x, y, yaw) from ``gt_crs`` (default the map file's) into the
    working CRS; a track that misses the map entirely is a ConfigError (another CRS, most likely)."""
    conv = m.from_crs(gt_crs)
    out = convert_rows(g, conv) if not conv.identity else g
    if len(out) and not m.contains(out[:, 1:3], margin_m=-1000.0).any():
        raise ConfigError(f"{path}: the ground truth lies outside the map ({m.describe_bounds()}) when read in "
                          f"{conv.src.to_string() if conv.src is not None else 'the map frame'}; "
                          "give its CRS with --gt-crs")
    return out


def _crs_summary(m: Any, to_out: Any) -> dict:
    def name(c: Any) -> str | None:
        if c is None:
            return None
        code = c.to_epsg()
        return f"EPSG:{code}" if code else c.name

    return {"working": name(m.crs), "map_file": name(m.native_crs or m.crs), "output": to_out.name,
            "reprojected": bool(m.reprojected), "resolution_m": m.resolution}


def mode_from_args(args: Any) -> str:
    """The mode ``bevloc localize`` runs: ``--mode``, ``--classical`` (= ``--mode classical``),
    "learned" for a ``--checkpoint`` without ``--mode``, else ``DEFAULT_MODE``; a contradiction
    (``--classical --mode learned``, ``--mode classical --checkpoint``) is a ConfigError."""
    mode = getattr(args, "mode", None)
    if getattr(args, "classical", False):
        if mode not in (None, "classical"):
            raise ConfigError(f"--classical contradicts --mode {mode}")
        mode = "classical"
    ckpt = getattr(args, "checkpoint", None)
    if mode is None and ckpt:
        mode = "dense" if _is_dense_file(ckpt) else "learned"
    mode = mode or DEFAULT_MODE
    if mode == "classical" and ckpt:
        raise ConfigError("--checkpoint: the classical mode runs no model (use --mode learned, combined or dense)")
    return mode


def load_model_for(args: Any):
    """The model ``bevloc localize`` runs: None in the classical mode (``mode_from_args``); in the
    dense mode, and in the combined mode without a ``--checkpoint`` or with a dense one, the dense
    model (``load_dense_model``: ``--checkpoint`` or the shipped one); else (the learned mode, the
    combined mode with a chip checkpoint) the embedding backend (``bevloc.backends``) of the
    ``--checkpoint`` file or the shipped chip model, on ``--backend``."""
    mode = mode_from_args(args)
    if mode == "classical":
        return None
    if mode == "dense" or (mode == "combined" and (args.checkpoint is None or _is_dense_file(args.checkpoint))):
        return load_dense_model(args.checkpoint, getattr(args, "backend", "auto"))
    return load_backend(args.checkpoint, getattr(args, "backend", "auto"))


def _is_dense_file(path) -> bool:
    """Whether ``path`` is a dense model (a ``bevloc train-dense`` checkpoint or its ONNX export)."""
    from ..models.dense_config import is_dense_checkpoint, is_dense_onnx

    return bool(path) and (is_dense_checkpoint(path) or is_dense_onnx(path))


def load_dense_model(path=None, backend: str = "auto"):
    """The dense mode's model: ``path`` (a ``bevloc train-dense`` safetensors file: torch; an
    ``export_dense_onnx`` folder: ONNX Runtime) or the shipped one: its ONNX export, unless
    ``backend`` is torch (the same numbers within 2e-5; ONNX Runtime is faster on a CPU)."""
    from ..backends.dense_onnx import OnnxDenseNet
    from ..models import DEFAULT_DENSE_CHECKPOINT, DEFAULT_DENSE_ONNX
    from ..models.dense_config import is_dense_onnx

    if path is not None and (Path(path).is_dir() or is_dense_onnx(path)):
        return OnnxDenseNet(path)
    if path is None and backend != "torch":
        if not (DEFAULT_DENSE_ONNX / "manifest.json").is_file():
            raise CheckpointError(f"the shipped dense model's ONNX export {DEFAULT_DENSE_ONNX} is missing from this install")
        return OnnxDenseNet(DEFAULT_DENSE_ONNX)
    if path is None and not DEFAULT_DENSE_CHECKPOINT.is_file():
        raise CheckpointError(f"the shipped dense model {DEFAULT_DENSE_CHECKPOINT} is missing from this install; pass --checkpoint")
    from ..models.dense import load_dense

    return load_dense(path or DEFAULT_DENSE_CHECKPOINT)[0]


#: ``bevloc localize``'s mode without ``--mode``, ``--classical`` or ``--checkpoint``: the mode
#: with the best pooled APE on the real development places (README "Modes on real imagery"): the
#: classical and the shipped dense matcher together
DEFAULT_MODE = "combined"


def localize_bag(
    bag: str | Path,
    map_path: str | Path,
    out: str | Path,
    config: Any = None,
    model: Any = None,
    topics: Any = None,
    gt: str | Path | None = None,
    max_frames: int | None = None,
    volumes: int = 4,
    explicit_topics: dict[str, str | None] | None = None,
    progress: bool = True,
    output_crs: Any = None,
    gt_crs: Any = None,
    rerun: str | Path | None = None,
    mode: str | None = None,
    prefetch: int | None = None,
) -> dict:
    """Localize ``bag`` in the map at ``map_path``; writes ``out``/trajectory.tum, trajectory_online.tum,
    trajectory.csv, trajectory.png, volumes/ and summary.json, and returns the summary.

    ``model``: an embedding backend or ``BEVLocModel`` (learned mode) or None (classical mode);
    ``mode``: ``Localizer``'s (None: learned with a model, else classical; "combined" runs both
    matchers and needs the model). ``gt``: a TUM file in the
    map file's CRS for the metrics. ``explicit_topics``: role -> topic the user named (must exist).
    The localizer works in the map's working CRS (true metres, ``bevloc.maps.crs``); the
    trajectories are written in ``output_crs`` (anything pyproj accepts; default the map file's
    CRS), ``config``'s initial position/heading in the map file's CRS, and ``gt`` in ``gt_crs``
    (default: the map file's CRS).
    Metrics are in working-frame metres.
    ``rerun``: also write a rerun recording of the run there (``recording``; None: nothing, no import).
    ``prefetch``: frames read ahead in a background thread (None: ``stream.prefetch_frames_for`` the mode).
    """
    t_start = time.perf_counter()
    out = output_dir(out, "out")
    m = load_map(map_path)
    cfg = _initial_pose_in_working_crs(config or LocalizerConfig(), m)
    to_out = m.to_crs(output_crs)
    g = _ground_truth_in_working_crs(read_tum(gt), m, gt, gt_crs) if gt else None  # checked before the run
    reader = BagReader(bag, topics=topics or TopicConfig())
    if explicit_topics:
        _check_explicit_topics(str(bag), explicit_topics, reader)
    loc = Localizer(cfg, m, model, mode=mode)
    recorder = open_recorder(rerun, m, loc.mode, gt=g, bag=bag)
    writer = TrajectoryWriter(out, to_out)
    (out / "volumes").mkdir(exist_ok=True)
    clock = {"setup": time.perf_counter() - t_start}
    prefetch = prefetch_frames_for(loc.mode) if prefetch is None else int(prefetch)
    run = stream_frames(reader.frames(), loc, m, writer, recorder, out, max_frames, volumes, progress, prefetch)
    clock["loop"] = run.seconds
    if not run.est_rows:
        raise ConfigError(
            f"{bag}: no pose could be estimated ({run.frames} frames read): the initial pose needs a GPS fix "
            "(check --gps-topic and --gps) and a heading (ENU odometry, --initial-yaw, or a GPS track)"
        )
    t = time.perf_counter()
    final, reg_xy = _finish_trajectories(out, loc, to_out)
    t = _lap(clock, "smooth", t)
    assert run.first is not None  # set with the first estimate
    odom_w = odom_in_world(np.asarray(run.odoms), *run.first)
    summary = _summary(bag, map_path, m, to_out, reader, loc, run)
    tracks = {"odometry": odom_w[:, :2], "BEVLoc": final[:, 1:3]}
    if g is not None:
        tracks = {"ground truth": g[:, 1:3], **tracks}
        summary["metrics_vs_ground_truth"] = _metrics(final, np.asarray(run.est_rows), odom_w, g)
        summary["registration_integrity"] = _integrity(loc.graph.registrations, g)
    elif run.gps_xy:
        tracks = {"GPS": np.asarray(run.gps_xy), **tracks}
    t = _lap(clock, "metrics", t)
    plot_trajectory(out / "trajectory.png", m, tracks, np.asarray(reg_xy) if reg_xy else None)
    _lap(clock, "plot", t)
    wall = time.perf_counter() - t_start
    clock["other"] = max(0.0, wall - sum(clock.values()))
    summary["wall_seconds"] = round(wall, 3)
    summary["run_seconds"] = {k: round(v, 3) for k, v in clock.items()}
    write_json_atomic(out / "summary.json", summary)
    return summary


def _lap(clock: dict[str, float], name: str, since: float) -> float:
    now = time.perf_counter()
    clock[name] = now - since
    return now


def _finish_trajectories(out: Path, loc: Localizer, to_out: Any) -> tuple[np.ndarray, list[list[float]]]:
    """After the loop: the final outcome of held registrations into trajectory.csv, the online
    trajectory.tum kept as trajectory_online.tum, and the smoothed (LM) trajectory written as
    trajectory.tum. Returns (smoothed rows (N, 4) [stamp, x, y, yaw], accepted registrations' [x, y])."""
    finalize_registrations(out / "trajectory.csv", loc.graph.registrations)
    write_registrations(out / "registrations.csv", loc.graph.registrations, to_out)
    reg_xy = [[r.x, r.y] for r in loc.graph.registrations if r.accepted]  # final outcomes, confirmed-later included
    (out / "trajectory.tum").replace(out / "trajectory_online.tum")
    smoothed = loc.smooth()
    final = np.array([[s.stamp, s.x, s.y, s.yaw] for s in smoothed])
    write_trajectory_tum(out / "trajectory.tum", final, to_out)
    return final, reg_xy


def _metrics(final: np.ndarray, est: np.ndarray, odom_w: np.ndarray, g: np.ndarray) -> dict:
    """APE/RPE of the smoothed and the online trajectory and of the odometry against ground truth."""
    return {
        "bevloc": trajectory_errors(final[:, 0], final[:, 1:], g[:, 0], g[:, [1, 2, 3]]),
        "bevloc_online": trajectory_errors(est[:, 0], est[:, 1:], g[:, 0], g[:, [1, 2, 3]]),
        "odometry": trajectory_errors(est[:, 0], odom_w, g[:, 0], g[:, [1, 2, 3]]),
    }


def _integrity(records, g: np.ndarray) -> dict:
    """``registration_integrity`` of the accepted registrations (final outcomes), all sources
    together and per source: the share further from the ground truth than 3 sigma of their own
    factor's covariance."""
    acc = [r for r in records if r.accepted and r.covariance is not None]

    def of(rs) -> dict:
        cov = np.array([[[r.covariance[0], r.covariance[1]], [r.covariance[1], r.covariance[2]]] for r in rs]).reshape(-1, 2, 2)
        return registration_integrity(np.array([r.stamp for r in rs]), np.array([[r.x, r.y] for r in rs]).reshape(-1, 2), cov,
                                      g[:, 0], g[:, 1:3])

    out = {"all": of(acc)}
    for source in sorted({r.source for r in acc} - {""}):
        out[source] = of([r for r in acc if r.source == source])
    return out


def _summary(bag: Any, map_path: Any, m: AerialMap, to_out: Any, reader: BagReader, loc: Localizer, run: StreamResult) -> dict:
    """summary.json without the metrics: counts, timings, reader and fusion statistics, topics, CRS."""
    n, elapsed = run.frames, run.seconds
    return {
        "bag": str(bag), "map": str(map_path), "mode": loc.mode, "frames": n, "seconds": round(elapsed, 3),
        "frames_per_second": round(n / max(elapsed, 1e-9), 2),
        "ms_per_frame": round(1e3 * elapsed / max(n, 1), 3), "stage_ms_per_frame": loop_stages_ms(run, loc),
        "prefetch_frames": run.prefetch,
        "reader": dataclasses.asdict(reader.stats) if dataclasses.is_dataclass(reader.stats) else {},
        "fusion": loc.graph.stats(), "timings_ms": loc.timings(),
        "chip_cache": loc.matcher.cache_stats(),
        "topics": {k: getattr(reader.topics, k) for k in ("image", "depth", "camera_info", "odometry", "gps")},
        "crs": _crs_summary(m, to_out),
    }
