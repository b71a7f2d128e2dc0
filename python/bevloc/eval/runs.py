"""One localization run per (trajectory, method, setting), resumable, and what its files tell.

A run is ``localize_bag`` into ``<out>/runs/<world>/<trajectory>/<method>/<setting>/``; a folder
whose ``summary.json`` exists is complete (``localize_bag`` writes it last, atomically) and is
reused while its ``eval_key.json`` (bag, checkpoint and its mtime, GPS mode, ``max_frames``, the
localizer configuration and a fingerprint of the installed bevloc code) matches, so an interrupted
evaluation loses nothing it finished and a changed one (data, settings or code) reruns.

Registrations are read back from the run's ``trajectory.csv`` (one row per keyframe; see
``localize.outputs``): every tried registration counts for the acceptance rate; the accepted ones
(status ``ok``: passed the matcher's outlier tests and the fusion's gate) are scored against the
ground truth linearly interpolated at their stamp (inside the ground truth's time span only).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._atomic import write_json_atomic
from ..fusion import FusionConfig
from ..localize.localizer import LocalizerConfig
from ..localize.run import localize_bag
from ..config import to_dict
from .config import EvalConfig, Method
from .data import EvalTrajectory

__all__ = ["RegistrationSet", "run_dir", "run_key", "ensure_run", "read_registrations", "gt_at"]


def run_dir(out: Path, world: str, traj: str, method: str, setting: str) -> Path:
    return Path(out) / "runs" / world / traj / method / setting


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over the installed bevloc package's Python sources and compiled extension (path and
    bytes), so that a run made by other code is not reused."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".so", ".pyd")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _localizer_config(gps_mode: str):
    return LocalizerConfig(fusion=dataclasses.replace(FusionConfig(), gps_mode=gps_mode))


def run_key(traj: EvalTrajectory, method: Method, gps_mode: str, cfg: EvalConfig) -> dict:
    """What a run depends on: a complete run is reused only while this matches."""
    ck = Path(method.checkpoint) if method.checkpoint else None
    return {"bag": str(traj.bag), "gt": str(traj.gt), "method": method.name, "checkpoint": str(ck) if ck else None,
            "checkpoint_mtime": ck.stat().st_mtime if ck else None, "gps_mode": gps_mode, "max_frames": cfg.max_frames,
            "config": json.loads(json.dumps(to_dict(_localizer_config(gps_mode)), default=str)), "code": code_fingerprint()}


def ensure_run(out_dir: Path, traj: EvalTrajectory, map_tif: Path, method: Method, model, gps_mode: str, cfg: EvalConfig) -> tuple[dict, bool]:
    """(the run's summary, whether it was computed now): reuses a complete run folder
    (``summary.json`` written) whose ``eval_key.json`` matches ``run_key``; else runs it again."""
    done, key_file = out_dir / "summary.json", out_dir / "eval_key.json"
    key = run_key(traj, method, gps_mode, cfg)
    if done.is_file() and key_file.is_file() and json.loads(key_file.read_text()) == key:
        return json.loads(done.read_text()), False
    key_file.unlink(missing_ok=True)
    done.unlink(missing_ok=True)
    lcfg = _localizer_config(gps_mode)
    summary = localize_bag(traj.bag, map_tif, out_dir, lcfg, model=model if method.learned else None, gt=traj.gt,
                           max_frames=cfg.max_frames, volumes=1, progress=False)
    write_json_atomic(key_file, key)
    return summary, True


def gt_at(stamps: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth [N x 2] (x, y) linearly interpolated at ``stamps`` [N] from TUM rows [M x 4]
    (stamp, x, y, yaw), and the mask [N] of stamps inside its time span (others are NaN)."""
    t = np.asarray(stamps, dtype=np.float64)
    inside = (t >= gt[0, 0]) & (t <= gt[-1, 0])
    xy = np.column_stack([np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])])
    xy[~inside] = np.nan
    return xy, inside


@dataclass(frozen=True)
class RegistrationSet:
    """The registrations of one run: counts and the accepted ones with their ground truth."""

    tried: int  #: registrations attempted (rows with ``reg_tried``)
    accepted: int  #: rows with status ``ok``
    stamps: np.ndarray  #: [A] s, accepted registrations scored (ground truth available)
    xy: np.ndarray  #: [A x 2] m, map CRS
    cov: np.ndarray  #: [A x 2 x 2] m^2, the matcher's covariance (NaN when the CSV lacks it)
    gt_xy: np.ndarray  #: [A x 2] m, ground truth at the stamps
    #: [A] int, how many axes of ``cov`` the matcher marked unobserved (its largest eigen-axes;
    #: ``reg_unobserved_axes``, 0 when the CSV lacks the column)
    unobserved: np.ndarray | None = None

    @property
    def errors(self) -> np.ndarray:
        """[A] m, Euclidean position errors."""
        return np.hypot(*(self.xy - self.gt_xy).T) if len(self.xy) else np.zeros(0)


def _f(row: dict, key: str) -> float:
    v = row.get(key, "")
    return float(v) if v not in ("", None) else math.nan


def read_registrations(csv_path: Path, gt: np.ndarray) -> RegistrationSet:
    """Registrations of a run's ``trajectory.csv`` against TUM ground truth rows [M x 4]."""
    with Path(csv_path).open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("reg_tried") == "1"]
    acc = [r for r in rows if r.get("reg_accepted") == "1"]
    stamps = np.array([_f(r, "stamp") for r in acc], dtype=np.float64)
    xy = np.array([[_f(r, "reg_x"), _f(r, "reg_y")] for r in acc], dtype=np.float64).reshape(-1, 2)
    cov = np.array([[[_f(r, "reg_cov_xx"), _f(r, "reg_cov_xy")], [_f(r, "reg_cov_xy"), _f(r, "reg_cov_yy")]] for r in acc],
                   dtype=np.float64).reshape(-1, 2, 2)
    unobs = np.array([int(r.get("reg_unobserved_axes") or 0) for r in acc], dtype=np.int64)
    g, inside = gt_at(stamps, gt) if len(stamps) else (np.zeros((0, 2)), np.zeros(0, dtype=bool))
    return RegistrationSet(len(rows), len(acc), stamps[inside], xy[inside], cov[inside], g[inside], unobs[inside])
