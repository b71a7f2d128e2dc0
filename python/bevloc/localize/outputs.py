"""Outputs of ``bevloc localize``, written as the run goes so an interrupted run leaves valid files.

* ``trajectory.tum``: ``stamp x y z qx qy qz qw`` per keyframe, x/y in the output CRS (the map
  file's own CRS unless ``--output-crs`` names another; metres, or degrees lon/lat in a
  geographic CRS), z = 0, the heading as a rotation about z (counter-clockwise from that CRS's
  grid east; from east in a geographic CRS). While running it holds the online (iSAM2) estimates, one
  flushed line per frame; at the end it is replaced atomically by the smoothed (LM) trajectory and
  the online one is kept as ``trajectory_online.tum``.
* ``trajectory.csv``: per keyframe the online estimate, its covariance (xx, xy, yy, yaw std) and
  the registration diagnostics of that frame (if one was tried), including the matcher's 2-D
  position covariance ``reg_cov_xx/xy/yy`` (m^2, world frame; before the fusion's sigma floor).
  Positions and headings are in the output CRS like the TUM file; covariances and sigmas stay in
  metres of the working frame (``bevloc.maps.crs``); ``odom_*`` are in the odometry's own frame.
  A registration held for motion confirmation (``FusionConfig.confirm_travel_m``) is written as
  ``held: ...`` with ``reg_accepted`` 0; at the end the file is rewritten atomically with the final
  outcome (``ok: confirmed later``, or ``unconfirmed: ...``), see ``finalize_registrations``.
* ``registrations.csv`` (atomic, at the end): one row per registration offered to the graph, of
  every source (``reg_source``; the combined mode offers two per registration time, and
  trajectory.csv shows an accepted one), with its final outcome, its squared Mahalanobis distance
  to the prediction and the position covariance of its factor (the floor included).
* ``summary.json`` (atomic): counts, timings, metrics when ground truth or GPS is available.
  Timings: ``timings_ms`` the median milliseconds per call of each localizer stage;
  ``stage_ms_per_frame`` the frame loop's wall time per frame (means) split into ``read`` (bag
  reading, decoding, synchronisation), the localizer's stages (``odometry``, ``graph``, the
  window, ``bev_render``/``ground_window``, ``register``, ``gate``, ``estimate`` and
  ``step_other``, the rest of ``Localizer.step``), ``recorder``, ``outputs``, ``pictures``,
  ``progress``, ``close`` (the final flush) and ``other``: they add up to ``ms_per_frame``
  (= ``seconds`` / ``frames``, the loop); ``run_seconds`` splits ``wall_seconds``, the whole run
  up to writing the summary, into ``setup``, ``loop``, ``smooth``, ``metrics``, ``plot``, ``other``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from .._atomic import write_text_atomic
from ..errors import InvalidValueError
from ..maps.crs import PoseConverter
from ..trajectory import tum_line, write_tum

__all__ = ["TrajectoryWriter", "convert_rows", "write_trajectory_tum", "finalize_registrations", "write_registrations", "UNCONFIRMED",
           "REGISTRATION_FIELDS"]

#: the final ``reg_status`` of a held registration that no later one confirmed
UNCONFIRMED = "unconfirmed: no later registration agreed with it"

CSV_FIELDS = [
    "stamp", "x", "y", "yaw", "cov_xx", "cov_xy", "cov_yy", "yaw_std", "odom_x", "odom_y", "odom_yaw",
    "reg_tried", "reg_accepted", "reg_status", "reg_x", "reg_y", "reg_yaw", "reg_score", "reg_sigma_max",
    "reg_cov_xx", "reg_cov_xy", "reg_cov_yy", "reg_unobserved_axes", "reg_source",
]
#: ``registrations.csv``: one row per registration offered to the graph, every source, final outcomes
REGISTRATION_FIELDS = ["stamp", "source", "key", "x", "y", "accepted", "status", "mahalanobis2", "cov_xx", "cov_xy", "cov_yy"]


def _digits(converter: PoseConverter | None) -> int:
    """Decimals of an output coordinate: 0.1 mm in metres, about 0.1 mm in degrees."""
    return 9 if converter is not None and converter.dst is not None and converter.dst.is_geographic else 4


def _units(converter: PoseConverter | None) -> str:
    if converter is None:
        return "map CRS, metres"
    return f"{converter.name}, {'degrees lon/lat' if _digits(converter) == 9 else 'metres'}"


def convert_rows(rows: np.ndarray, converter: PoseConverter | None) -> np.ndarray:
    """(N, 4) [stamp, x, y, yaw] from the working CRS into ``converter``'s output CRS."""
    r = np.array(rows, dtype=np.float64, ndmin=2)
    if converter is None or converter.identity or not len(r):
        return r
    xy, yaw = converter.poses(r[:, 1:3], r[:, 3])
    return np.column_stack([r[:, 0], xy, yaw])


def write_trajectory_tum(path: Path, rows: np.ndarray, converter: PoseConverter | None = None) -> Path:
    """Write (N, 4) [stamp, x, y, yaw] working-frame rows as TUM in ``converter``'s output CRS
    (default: unchanged), atomically."""
    return write_tum(path, convert_rows(rows, converter), f"stamp x y z qx qy qz qw ({_units(converter)})",
                     position_digits=_digits(converter))


def _final_status(rec) -> str:
    return UNCONFIRMED if rec.reason.startswith("held") else rec.reason


def write_registrations(path: Path, records, converter: PoseConverter | None = None) -> Path:
    """``registrations.csv`` (atomically): every ``FusionGraph.registrations`` record with its final
    outcome; x/y in the output CRS like trajectory.csv, the factor's covariance in working-frame m^2
    (empty for one refused before the gate)."""
    nd = _digits(converter)
    finite = [math.isfinite(r.x) and math.isfinite(r.y) for r in records]
    # every finite position converted in one call: [stamp, x, y, yaw] rows, yaw unused
    out = iter(convert_rows(np.array([[r.stamp, r.x, r.y, 0.0] for r, f in zip(records, finite) if f]).reshape(-1, 4), converter))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=REGISTRATION_FIELDS)
    w.writeheader()
    for r, f in zip(records, finite):
        xy = ("", "")
        if f:
            _, x, y, _ = next(out)
            xy = (f"{x:.{nd}f}", f"{y:.{nd}f}")
        c = ("", "", "") if r.covariance is None else tuple(f"{v:.6g}" for v in r.covariance)
        w.writerow({"stamp": f"{r.stamp:.9f}", "source": r.source, "key": "" if r.key is None else r.key, "x": xy[0], "y": xy[1],
                    "accepted": int(r.accepted), "status": _final_status(r),
                    "mahalanobis2": "" if r.mahalanobis2 is None else f"{r.mahalanobis2:.4g}",
                    "cov_xx": c[0], "cov_xy": c[1], "cov_yy": c[2]})
    return write_text_atomic(Path(path), buf.getvalue())


def finalize_registrations(csv_path: Path, records) -> int:
    """Rewrite ``trajectory.csv`` (atomically) with the final outcome of every registration that was
    held for motion confirmation. ``records``: ``FusionGraph.registrations`` in order; each row with
    ``reg_tried`` 1 shows one of the records of its stamp (the one of its ``reg_source``; the
    combined mode offers one per source). Returns the number of rows changed."""
    if not any(r.reason.startswith(("held", "ok: confirmed")) for r in records):
        return 0  # nothing was ever held: the file is final already
    with Path(csv_path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    tried = [row for row in rows if row.get("reg_tried") == "1"]
    groups: list[list] = []  # the records of one frame: consecutive, one stamp
    for r in records:
        if groups and groups[-1][0].stamp == r.stamp:
            groups[-1].append(r)
        else:
            groups.append([r])
    if len(tried) != len(groups):
        raise InvalidValueError(f"{csv_path}: {len(tried)} registration rows for {len(groups)} registration times")
    changed = 0
    for row, group in zip(tried, groups):
        rec = next((r for r in group if r.source == row.get("reg_source", "")), group[0])
        status = _final_status(rec)
        if row["reg_status"] != status:
            row["reg_status"], row["reg_accepted"] = status, str(int(rec.accepted))
            changed += 1
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(Path(csv_path), buf.getvalue())
    return changed


class TrajectoryWriter:
    """Appends one TUM line and one CSV row per keyframe, flushed immediately; positions and
    headings converted by ``converter`` (working CRS -> output CRS; None = unchanged)."""

    def __init__(self, out_dir: Path, converter: PoseConverter | None = None) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.converter = None if converter is None or converter.identity else converter
        self._nd = _digits(converter)
        self._tum = (self.out_dir / "trajectory.tum").open("w")
        self._tum.write(f"# stamp x y z qx qy qz qw ({_units(converter)}; online estimate)\n")
        self._csv_file = (self.out_dir / "trajectory.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._csv_file, fieldnames=CSV_FIELDS)
        self._csv.writeheader()
        self.rows = 0

    def _pose(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        if self.converter is None:
            return x, y, yaw
        xy, a = self.converter.poses(np.array([[x, y]]), np.array([yaw]))
        return float(xy[0, 0]), float(xy[0, 1]), float(a[0])

    def write(self, est, odom: np.ndarray, reg=None, status: str | None = None, source: str | None = None) -> None:
        nd = self._nd
        x, y, yaw = self._pose(est.x, est.y, est.yaw)
        self._tum.write(tum_line((est.stamp, x, y, yaw), position_digits=nd))
        c = est.covariance
        row = {
            "stamp": f"{est.stamp:.9f}", "x": f"{x:.{nd}f}", "y": f"{y:.{nd}f}", "yaw": f"{yaw:.6f}",
            "cov_xx": f"{c[0, 0]:.6g}", "cov_xy": f"{c[0, 1]:.6g}", "cov_yy": f"{c[1, 1]:.6g}", "yaw_std": f"{math.sqrt(max(c[2, 2], 0)):.6g}",
            "odom_x": f"{odom[0]:.4f}", "odom_y": f"{odom[1]:.4f}", "odom_yaw": f"{odom[2]:.6f}",
            "reg_tried": int(reg is not None), "reg_accepted": int(status == "ok"), "reg_status": status or "",
            "reg_source": source or "",
        }
        if reg is not None:
            rx, ry, ryaw = self._pose(reg.x, reg.y, reg.yaw)
            row.update({"reg_x": f"{rx:.{nd}f}", "reg_y": f"{ry:.{nd}f}", "reg_yaw": f"{ryaw:.6f}",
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
