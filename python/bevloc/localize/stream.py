"""The frame loop of ``localize_bag``: each frame of the bag through the ``Localizer``, its outputs
written as it goes (``outputs.TrajectoryWriter``, the rerun recorder, a few volume pictures), and
the progress bar; what the rest of the run needs is gathered in a ``StreamResult``, with the
loop's wall time split by part (``loop_stages_ms``). In the classical mode the bag is read
``PREFETCH_FRAMES`` frames ahead in a background thread (``prefetch_frames_for``,
``bevloc.io.prefetch.Prefetch``). Every ``RELEASE_EVERY`` frames the
heap that is free but still mapped goes back to the OS (``release_free_heap``).
"""

from __future__ import annotations

import ctypes
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._progress import progress as progress_bar
from ..errors import InvalidValueError
from ..io.frame import GpsFix
from ..io.prefetch import Prefetch
from ..maps import AerialMap
from .localizer import Localizer, StepResult
from .outputs import TrajectoryWriter

__all__ = ["StreamResult", "gps_in_world", "stream_frames", "loop_stages_ms", "release_free_heap", "VOLUME_EVERY", "RELEASE_EVERY",
           "PREFETCH_FRAMES", "prefetch_frames_for"]

#: a volume picture is drawn for registration k when ``k % VOLUME_EVERY == 1`` (up to ``volumes``)
VOLUME_EVERY = 25
#: frames between two ``release_free_heap`` calls
RELEASE_EVERY = 10
#: frames the bag is read ahead of the localizer in a background thread (``bevloc.io.prefetch``),
#: in the modes where that pays (``prefetch_frames_for``)
PREFETCH_FRAMES = 2


def prefetch_frames_for(mode: str) -> int:
    """Frames to read ahead in ``mode``: ``PREFETCH_FRAMES`` in the classical mode, 0 (read in the
    loop) in the modes that run a network. Measured on 2 cores with ``benchmarks/bench_localize.py
    --frames 600 --prefetch-reference`` (three runs): reading ahead made the classical mode
    1.13-1.29x as fast, the dense mode 0.84-0.98x and the combined mode 0.92-1.03x, as their
    networks and the Rust kernels already keep both cores busy and the reading thread competes
    with them."""
    return PREFETCH_FRAMES if mode == "classical" else 0


def _malloc_trim():
    """glibc's ``malloc_trim``, or None off glibc."""
    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):  # not glibc (macOS has no malloc_trim; Windows no CDLL(None))
        return None


_TRIM = _malloc_trim()


def release_free_heap() -> bool:
    """Hand the heap memory that is free but still mapped back to the OS (glibc ``malloc_trim``;
    False elsewhere). The learned mode's inference frees and reallocates large buffers in several
    threads, and glibc keeps the freed pages: measured with ``tools/memory_profile.py`` (learned
    mode, torch backend, first 100 frames of a synthetic drive) the resident heap grew from 377 to
    1027 MB without it, and was 446 MB right after one call at frame 100. It frees nothing in
    use, so no result changes; the loop calls it every ``RELEASE_EVERY`` frames ("memory")."""
    return bool(_TRIM is not None and _TRIM(0) >= 0)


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
    prefetch: int = 0  #: frames the bag was read ahead in a background thread (0: in the loop)
    #: wall seconds of the loop's parts: "read", "step", "recorder", "outputs", "pictures",
    #: "memory", "progress", "close" (``loop_stages_ms`` splits "step" further)
    stage_seconds: dict[str, float] = field(default_factory=dict)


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


def _lap(seconds: dict[str, float], name: str, since: float) -> float:
    """Add the time since ``since`` (``time.perf_counter``) to ``seconds[name]``; returns now."""
    now = time.perf_counter()
    seconds[name] = seconds.get(name, 0.0) + now - since
    return now


def stream_frames(frames: Any, loc: Localizer, m: AerialMap, writer: TrajectoryWriter, recorder: Any, out: Path,
                  max_frames: int | None = None, volumes: int = 4, progress: bool = True,
                  prefetch: int = 0) -> StreamResult:
    """Run ``loc`` over ``frames`` (at most ``max_frames``), writing each estimate with ``writer``
    and each frame to ``recorder``; the writer and the recorder are closed at the end, also on
    error. ``prefetch`` > 0: ``frames`` is read that many frames ahead in a background thread
    (``bevloc.io.prefetch``); 0: in the loop. The loop's wall time is split into
    ``StreamResult.stage_seconds`` ("read" is then the time the loop waited for a frame)."""
    res = StreamResult(prefetch=max(0, int(prefetch)))
    sec = res.stage_seconds
    sec.update(dict.fromkeys(("read", "step", "recorder", "outputs", "pictures", "memory", "progress", "close"), 0.0))
    t0 = t = time.perf_counter()
    bar = progress_bar(unit="frame", file=sys.stderr, desc=f"localize ({loc.mode})", disable=not progress)
    it = Prefetch(frames, depth=prefetch, limit=max_frames) if prefetch > 0 else iter(frames)
    try:
        t = _lap(sec, "progress", t)
        while max_frames is None or res.frames < max_frames:
            frame = next(it, None)
            t = _lap(sec, "read", t)
            if frame is None:
                break
            res.frames += 1
            r = loc.step(frame)
            t = _lap(sec, "step", t)
            recorder.frame(frame, r, loc)
            t = _lap(sec, "recorder", t)
            xy = gps_in_world(m, frame.gps)
            if xy is not None:
                res.gps_xy.append(xy)
            if r.estimate is not None:
                e = r.estimate
                if res.first is None:
                    res.first = (np.array([e.x, e.y, e.yaw]), np.asarray(r.odom, dtype=np.float64))
                res.odoms.append(r.odom)
                res.est_rows.append([e.stamp, e.x, e.y, e.yaw])
                writer.write(e, r.odom, r.registration, r.registration_status, r.registration_source)
                res.accepted += r.registration_status == "ok"
            t = _lap(sec, "outputs", t)
            if r.estimate is not None:
                _save_volume(loc, r, out, volumes)
                t = _lap(sec, "pictures", t)
            if res.frames % RELEASE_EVERY == 0:
                release_free_heap()
                t = _lap(sec, "memory", t)
            bar.update(1)
            if r.estimate is not None:
                bar.set_postfix(fps=f"{res.frames / max(1e-9, time.perf_counter() - t0):.1f}", reg=res.accepted)
            t = _lap(sec, "progress", t)
    finally:
        if isinstance(it, Prefetch):
            it.close()
        bar.close()
        t = _lap(sec, "progress", t)
        writer.close()
        recorder.close()
        _lap(sec, "close", t)
        res.seconds = time.perf_counter() - t0
    return res


def loop_stages_ms(res: StreamResult, loc: Localizer) -> dict[str, float]:
    """Milliseconds per frame (means) of each part of the loop: ``read`` (bag reading, decoding,
    synchronisation; with ``prefetch`` the time the loop waited for the reading thread), the localizer's stages (``Localizer.stage_seconds``), ``recorder``,
    ``outputs`` (trajectory files, in-memory rows), ``pictures``, ``memory`` (``release_free_heap``
    every ``RELEASE_EVERY`` frames), ``progress``, ``close`` (the
    final flush and fsync) and ``other``, the rest of the loop's wall time; they add up to
    ``1000 * res.seconds / res.frames``."""
    sec = dict(res.stage_seconds)
    step = sec.pop("step", 0.0)
    inner = loc.stage_seconds()
    inner["step_other"] = max(0.0, step - sum(inner.values()))  # step as the loop timed it, less its stages
    parts = {"read": sec.pop("read", 0.0), **inner, **sec}
    parts["other"] = max(0.0, res.seconds - sum(parts.values()))
    n = max(res.frames, 1)
    return {k: round(1e3 * v / n, 3) for k, v in parts.items()}
