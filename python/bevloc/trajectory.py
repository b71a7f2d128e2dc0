"""Trajectories: the TUM file format and the errors of an estimated trajectory against ground truth.

A low-level module (it imports only ``errors``, ``types`` and ``_atomic``) so that the localizer,
the trainer and the evaluation share one reader, one writer and one set of trajectory metrics.

TUM: one pose per line, ``stamp x y z qx qy qz qw`` (seconds; metres, or degrees lon/lat in a
geographic CRS; the orientation as a unit quaternion), ``#`` starts a comment. ``read_tum`` gives
the planar part every consumer uses, rows ``[stamp, x, y, yaw]`` with yaw the heading about z.
``write_tum`` writes either such planar rows (z = 0 and a rotation about z alone, written as the
literal ``0.0 0.0 0.0`` for z, qx, qy) or full rows ``[stamp, x, y, z, qx, qy, qz, qw]``.

``odom_in_world`` re-anchors an odometry track at the first estimate (to draw or score it).

Metrics: ``trajectory_errors`` (APE RMSE and RPE over travelled distances, with the ``evo``
library), ``fine_rmse`` (the root-mean-square 2-D position error) and ``registration_integrity``
(how many registrations lie further from the truth than their own covariance allows).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ._atomic import write_bytes_atomic
from .errors import ConfigError, ShapeError
from .types import wrap_angle

__all__ = ["read_tum", "tum_line", "write_tum", "odom_in_world", "trajectory_errors", "fine_rmse", "registration_integrity"]


def read_tum(path: str | Path) -> np.ndarray:
    """TUM file -> (N, 4) [stamp, x, y, yaw] (yaw from the quaternion about z); ConfigError when
    a line does not have the eight columns."""
    a = np.loadtxt(path, comments="#", ndmin=2)
    if a.size and a.shape[1] != 8:
        raise ConfigError(f"{path}: expected 8 columns (stamp x y z qx qy qz qw), got {a.shape[1]}")
    if not a.size:
        return np.zeros((0, 4))
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    yaw = wrap_angle(np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2)))
    return np.column_stack([a[:, 0], a[:, 1], a[:, 2], yaw])


def tum_line(row: Iterable[float], stamp_digits: int = 9, position_digits: int = 4, quaternion_digits: int = 9) -> str:
    """One TUM line (with its newline) of a planar row [stamp, x, y, yaw] or a full row
    [stamp, x, y, z, qx, qy, qz, qw]; the numbers with the given decimals."""
    r = [float(v) for v in row]
    if len(r) == 4:
        stamp, x, y, yaw = r
        return (f"{stamp:.{stamp_digits}f} {x:.{position_digits}f} {y:.{position_digits}f} 0.0 0.0 0.0 "
                f"{math.sin(yaw / 2):.{quaternion_digits}f} {math.cos(yaw / 2):.{quaternion_digits}f}\n")
    if len(r) == 8:
        pos = " ".join(f"{v:.{position_digits}f}" for v in r[1:4])
        quat = " ".join(f"{v:.{quaternion_digits}f}" for v in r[4:])
        return f"{r[0]:.{stamp_digits}f} {pos} {quat}\n"
    raise ShapeError(f"TUM row: expected 4 (stamp x y yaw) or 8 (stamp x y z qx qy qz qw) values, got {len(r)}")


def write_tum(path: str | Path, rows: np.ndarray, header: str, stamp_digits: int = 9, position_digits: int = 4,
              quaternion_digits: int = 9) -> Path:
    """Write rows (N, 4) planar or (N, 8) full (``tum_line``) as a TUM file atomically, after one
    comment line ``# header``."""
    text = "".join(tum_line(r, stamp_digits, position_digits, quaternion_digits) for r in np.array(rows, dtype=np.float64, ndmin=2))
    write_bytes_atomic(Path(path), (f"# {header}\n" + text).encode())
    return Path(path)


def odom_in_world(odom: np.ndarray, first_est: np.ndarray, first_odom: np.ndarray) -> np.ndarray:
    """Odometry (N, 3) re-expressed in the world frame, anchored at the first estimate."""
    dyaw = first_est[2] - first_odom[2]
    c, s = math.cos(dyaw), math.sin(dyaw)
    d = odom[:, :2] - first_odom[:2]
    xy = first_est[:2] + np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])
    return np.column_stack([xy, wrap_angle(odom[:, 2] + dyaw)])


def fine_rmse(est_xy: np.ndarray, gt_xy: np.ndarray) -> float:
    """sqrt(mean ||est - gt||^2) over [N x 2] positions in metres."""
    e = np.asarray(est_xy, dtype=np.float64) - np.asarray(gt_xy, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] != 2:
        raise ShapeError(f"est_xy: expected shape (N, 2), got {e.shape}")
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else float("nan")


def registration_integrity(stamps: np.ndarray, xy: np.ndarray, cov: np.ndarray, gt_stamps: np.ndarray, gt_xy: np.ndarray,
                           sigmas: float = 3.0, max_dt: float = 0.05) -> dict[str, float]:
    """The integrity of registrations against ground truth: ``beyond_share`` is the share of them
    whose error ``e`` (registration minus the ground truth at its stamp, linearly interpolated)
    exceeds ``sigmas`` standard deviations of their own covariance, i.e. ``e^T C^-1 e > sigmas^2``;
    also their count, the median and 95th-percentile error (m) and the mean squared Mahalanobis
    error (2 when the covariances are calibrated). ``xy`` (N, 2) and ``cov`` (N, 2, 2) in the
    ground truth's metric frame; a registration more than ``max_dt`` s outside the ground truth's
    time span is left out."""
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    p, c = np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(cov, dtype=np.float64).reshape(-1, 2, 2)
    gs, g = np.asarray(gt_stamps, dtype=np.float64), np.asarray(gt_xy, dtype=np.float64)
    if not (len(t) == len(p) == len(c)) or g.shape != (len(gs), 2):
        raise ShapeError(f"registration_integrity: {len(t)} stamps, {len(p)} positions, {len(c)} covariances; ground truth {g.shape}")
    keep = (t >= gs[0] - max_dt) & (t <= gs[-1] + max_dt) if len(gs) else np.zeros(len(t), bool)
    t, p, c = t[keep], p[keep], c[keep]
    if not len(t):
        return {"registrations": 0, "beyond_share": float("nan"), "beyond": 0, "median_error_m": float("nan"),
                "p95_error_m": float("nan"), "mean_mahalanobis2": float("nan")}
    e = p - np.column_stack([np.interp(t, gs, g[:, 0]), np.interp(t, gs, g[:, 1])])
    d2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(c), e)
    norm = np.linalg.norm(e, axis=1)
    beyond = int(np.sum(d2 > sigmas**2))
    return {"registrations": int(len(t)), "beyond_share": beyond / len(t), "beyond": beyond,
            "median_error_m": float(np.median(norm)), "p95_error_m": float(np.percentile(norm, 95)),
            "mean_mahalanobis2": float(np.mean(d2))}


def _to_evo(stamps: np.ndarray, xyyaw: np.ndarray):
    from evo.core.trajectory import PoseTrajectory3D  # evo takes ~1 s to import (scipy, its own modules): only when measuring

    p = np.asarray(xyyaw, dtype=np.float64)
    xyz = np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))])
    half = p[:, 2] / 2
    quat_wxyz = np.column_stack([np.cos(half), np.zeros(len(p)), np.zeros(len(p)), np.sin(half)])
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=quat_wxyz, timestamps=np.asarray(stamps, dtype=np.float64))


def trajectory_errors(
    stamps_est: np.ndarray, est: np.ndarray, stamps_gt: np.ndarray, gt: np.ndarray, rpe_deltas_m: tuple[float, ...] = (10.0, 100.0), max_dt: float = 0.05
) -> dict[str, float]:
    """APE RMSE (m) and RPE RMSE over each travelled distance (m), via evo.

    est/gt: [N x 3] (x, y, yaw) in the world frame; trajectories are associated by stamp (nearest
    within ``max_dt`` s); no alignment is applied — the estimate is already in the map frame.
    RPE for a distance longer than the trajectory is NaN.
    """
    from evo.core import metrics, sync  # see _to_evo
    from evo.core.units import Unit

    t_gt, t_est = sync.associate_trajectories(_to_evo(stamps_gt, gt), _to_evo(stamps_est, est), max_diff=max_dt)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((t_gt, t_est))
    out = {"ape_rmse": float(ape.get_statistic(metrics.StatisticsType.rmse)), "matched_poses": int(t_gt.num_poses)}
    for d in rpe_deltas_m:
        rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=d, delta_unit=Unit.meters, all_pairs=True)
        try:
            rpe.process_data((t_gt, t_est))
            out[f"rpe_{d:g}m_rmse"] = float(rpe.get_statistic(metrics.StatisticsType.rmse))
        except Exception:  # noqa: BLE001 - evo raises when no pair spans the distance
            out[f"rpe_{d:g}m_rmse"] = float("nan")
    return out
