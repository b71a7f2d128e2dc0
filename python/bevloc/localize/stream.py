"""The frame loop of ``localize_bag``: each frame of the bag through the ``Localizer``, its outputs
written as it goes (``outputs.TrajectoryWriter``, the rerun recorder, a few volume pictures), and
the progress bar; what the rest of the run needs is gathered in a ``StreamResult``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._progress import progress as progress_bar
from ..errors import InvalidValueError
from ..io.frame import GpsFix
from ..maps import AerialMap
from .localizer import Localizer, StepResult
from .outputs import TrajectoryWriter

__all__ = ["StreamResult", "gps_in_world", "stream_frames", "VOLUME_EVERY"]

#: a volume picture is drawn for registration k when ``k % VOLUME_EVERY == 1`` (up to ``volumes``)
VOLUME_EVERY = 25


@dataclass
class StreamResult:
    """What the frame loop gathered."""

    frames: int = 0  #: frames read
    seconds: float = 0.0  #: wall time of the loop, s
    est_rows: list[list[float]] = field(default_factory=list)  #: online estimates [stamp, x, y, yaw]
    odoms: list[np.ndarray] = field(default_factory=list)  #: the odometry pose of each estimate
    gps_xy: list[np.ndarray] = field(default_factory=list)  #: usable GPS fixes in the working frame
    #: (first estimate [x, y, yaw], its odometry pose): anchors the odometry track in the world
    first: tuple[np.ndarray, np.ndarray] | None = None
    accepted: int = 0  #: registrations that became factors when tried (the progress bar's count)


def gps_in_world(m: AerialMap, fix: GpsFix | None) -> np.ndarray | None:
    """A usable fix (status >= 0, finite, |lat| <= 90) projected into the map's working frame [2];
    None for no fix, an invalid one, or a map without a CRS (a local frame has no lat/lon)."""
    if fix is None or fix.status < 0 or m.crs is None:
        return None
    try:
        return m.latlon_to_world(fix.latitude, fix.longitude).reshape(-1)[:2]
    except InvalidValueError:  # not finite, or |lat| > 90: this fix is skipped
        return None


def _save_volume(loc: Localizer, r: StepResult, out: Path, volumes: int) -> None:
    """A picture of this frame's correlation volume for every ``VOLUME_EVERY``-th registration,
    until ``out``/volumes holds ``volumes`` pictures."""
    if r.registration is None or volumes <= 0 or loc.last_volume is None or r.estimate is None:
        return
    k = len(loc.graph.registrations)
    if k % VOLUME_EVERY == 1 and len(list((out / "volumes").glob("*.png"))) < volumes:
        loc.save_volume_picture(out / "volumes" / f"reg_{k:05d}.png", f"t = {r.estimate.stamp:.1f} s: {r.registration_status}")


def stream_frames(frames: Any, loc: Localizer, m: AerialMap, writer: TrajectoryWriter, recorder: Any, out: Path,
                  max_frames: int | None = None, volumes: int = 4, progress: bool = True) -> StreamResult:
    """Run ``loc`` over ``frames`` (at most ``max_frames``), writing each estimate with ``writer``
    and each frame to ``recorder``; the writer and the recorder are closed at the end, also on
    error."""
    res = StreamResult()
    t0 = time.time()
    bar = progress_bar(unit="frame", file=sys.stderr, desc=f"localize ({loc.mode})", disable=not progress)
    try:
        for frame in frames:
            if max_frames is not None and res.frames >= max_frames:
                break
            res.frames += 1
            r = loc.step(frame)
            recorder.frame(frame, r, loc)
            bar.update(1)
            xy = gps_in_world(m, frame.gps)
            if xy is not None:
                res.gps_xy.append(xy)
            if r.estimate is None:
                continue
            e = r.estimate
            if res.first is None:
                res.first = (np.array([e.x, e.y, e.yaw]), np.asarray(r.odom, dtype=np.float64))
            res.odoms.append(r.odom)
            res.est_rows.append([e.stamp, e.x, e.y, e.yaw])
            writer.write(e, r.odom, r.registration, r.registration_status)
            res.accepted += r.registration_status == "ok"
            _save_volume(loc, r, out, volumes)
            bar.set_postfix(fps=f"{res.frames / max(1e-9, time.time() - t0):.1f}", reg=res.accepted)
    finally:
        bar.close()
        writer.close()
        recorder.close()
    res.seconds = time.time() - t0
    return res
