"""Outputs of ``bevloc localize``, written as the run goes so an interrupted run leaves valid files.

* ``trajectory.tum``: ``stamp x y z qx qy qz qw`` per keyframe, x/y in the map's CRS (m), z = 0,
  the heading as a rotation about z. While running it holds the online (iSAM2) estimates, one
  flushed line per frame; at the end it is replaced atomically by the smoothed (LM) trajectory and
  the online one is kept as ``trajectory_online.tum``.
* ``trajectory.csv``: per keyframe the online estimate, its covariance (xx, xy, yy, yaw std) and
  the registration diagnostics of that frame (if one was tried), including the matcher's 2-D
  position covariance ``reg_cov_xx/xy/yy`` (m^2, world frame; before the fusion's sigma floor).
  A registration held for motion confirmation (``FusionConfig.confirm_travel_m``) is written as
  ``held: ...`` with ``reg_accepted`` 0; at the end the file is rewritten atomically with the final
  outcome (``ok: confirmed later``, or ``unconfirmed: ...``), see ``finalize_registrations``.
* ``summary.json`` (atomic): counts, timings, metrics when ground truth or GPS is available.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import write_bytes_atomic
from ..types import wrap_angle
from ..errors import InvalidValueError

__all__ = ["TrajectoryWriter", "write_tum", "write_json_atomic", "read_tum", "finalize_registrations", "UNCONFIRMED"]

#: the final ``reg_status`` of a held registration that no later one confirmed
UNCONFIRMED = "unconfirmed: no later registration agreed with it"

CSV_FIELDS = [
    "stamp", "x", "y", "yaw", "cov_xx", "cov_xy", "cov_yy", "yaw_std", "odom_x", "odom_y", "odom_yaw",
    "reg_tried", "reg_accepted", "reg_status", "reg_x", "reg_y", "reg_yaw", "reg_score", "reg_sigma_max",
    "reg_cov_xx", "reg_cov_xy", "reg_cov_yy", "reg_unobserved_axes",
]


def _tum_line(stamp: float, x: float, y: float, yaw: float) -> str:
    return f"{stamp:.9f} {x:.4f} {y:.4f} 0.0 0.0 0.0 {math.sin(yaw / 2):.9f} {math.cos(yaw / 2):.9f}\n"


def write_tum(path: Path, rows: np.ndarray) -> Path:
    """Write (N, 4) [stamp, x, y, yaw] rows as TUM, atomically."""
    text = "".join(_tum_line(*r) for r in np.asarray(rows, dtype=np.float64))
    return _write_text_atomic(path, "# stamp x y z qx qy qz qw (map CRS, metres)\n" + text)


def read_tum(path: str | Path) -> np.ndarray:
    """TUM file -> (N, 4) [stamp, x, y, yaw] (yaw from the quaternion about z)."""
    a = np.loadtxt(path, comments="#", ndmin=2)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    yaw = wrap_angle(np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2)))
    return np.column_stack([a[:, 0], a[:, 1], a[:, 2], yaw])


def finalize_registrations(csv_path: Path, records) -> int:
    """Rewrite ``trajectory.csv`` (atomically) with the final outcome of every registration that was
    held for motion confirmation. ``records``: ``FusionGraph.registrations``, one per row with
    ``reg_tried`` 1, in order. Returns the number of rows changed."""
    if not any(r.reason.startswith(("held", "ok: confirmed")) for r in records):
        return 0  # nothing was ever held: the file is final already
    with Path(csv_path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    tried = [row for row in rows if row.get("reg_tried") == "1"]
    if len(tried) != len(records):
        raise InvalidValueError(f"{csv_path}: {len(tried)} registration rows for {len(records)} registrations")
    changed = 0
    for row, rec in zip(tried, records):
        status = UNCONFIRMED if rec.reason.startswith("held") else rec.reason
        if row["reg_status"] != status:
            row["reg_status"], row["reg_accepted"] = status, str(int(rec.accepted))
            changed += 1
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    w.writerows(rows)
    _write_text_atomic(Path(csv_path), buf.getvalue())
    return changed


def _write_text_atomic(path: Path, text: str) -> Path:
    write_bytes_atomic(Path(path), text.encode())
    return Path(path)


def write_json_atomic(path: Path, data: dict[str, Any]) -> Path:
    return _write_text_atomic(path, json.dumps(data, indent=2, default=float) + "\n")


class TrajectoryWriter:
    """Appends one TUM line and one CSV row per keyframe, flushed immediately."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._tum = (self.out_dir / "trajectory.tum").open("w")
        self._tum.write("# stamp x y z qx qy qz qw (map CRS, metres; online estimate)\n")
        self._csv_file = (self.out_dir / "trajectory.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._csv_file, fieldnames=CSV_FIELDS)
        self._csv.writeheader()
        self.rows = 0

    def write(self, est, odom: np.ndarray, reg=None, status: str | None = None) -> None:
        self._tum.write(_tum_line(est.stamp, est.x, est.y, est.yaw))
        c = est.covariance
        row = {
            "stamp": f"{est.stamp:.9f}", "x": f"{est.x:.4f}", "y": f"{est.y:.4f}", "yaw": f"{est.yaw:.6f}",
            "cov_xx": f"{c[0, 0]:.6g}", "cov_xy": f"{c[0, 1]:.6g}", "cov_yy": f"{c[1, 1]:.6g}", "yaw_std": f"{math.sqrt(max(c[2, 2], 0)):.6g}",
            "odom_x": f"{odom[0]:.4f}", "odom_y": f"{odom[1]:.4f}", "odom_yaw": f"{odom[2]:.6f}",
            "reg_tried": int(reg is not None), "reg_accepted": int(status == "ok"), "reg_status": status or "",
        }
        if reg is not None:
            row.update({"reg_x": f"{reg.x:.4f}", "reg_y": f"{reg.y:.4f}", "reg_yaw": f"{reg.yaw:.6f}",
                        "reg_score": f"{reg.score:.4f}", "reg_sigma_max": f"{reg.extras.get('sigma_max', float('nan')):.3f}",
                        "reg_cov_xx": f"{reg.covariance[0, 0]:.6g}", "reg_cov_xy": f"{reg.covariance[0, 1]:.6g}",
                        "reg_cov_yy": f"{reg.covariance[1, 1]:.6g}",
                        "reg_unobserved_axes": int(reg.extras.get("unobserved_axes", 0))})
        self._csv.writerow(row)
        self._tum.flush()
        self._csv_file.flush()
        self.rows += 1

    def close(self) -> None:
        for f in (self._tum, self._csv_file):
            if not f.closed:
                f.flush()
                os.fsync(f.fileno())
                f.close()
