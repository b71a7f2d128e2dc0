"""The two interfaces a localization mode implements: its ground-side window and its matcher.

A mode keeps a *window* of recent frames on the ground side (classical: the coloured ``LocalBev``;
learned: the ``LearnedGround`` BEV features) and a *matcher* that registers that window against
the aerial map around the fused estimate. The ``Localizer`` only feeds frames to the window and
hands it, with the prior, to the matcher:

    window.add(frame, odom)                    # every frame
    if window.ready(): matcher.register(window, prior)   # at the registration rate

``register`` derives its own search extent from ``prior.covariance`` (world frame, (x, y, yaw)),
refuses an estimate outside the map, and reports its stage timings and the scanned volume in
``Registration.diagnostics``. A matcher only accepts the window type of its own mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from ..types import Estimate, Registration

__all__ = ["GroundWindow", "Matcher", "StackBuffer"]


@runtime_checkable
class GroundWindow(Protocol):
    """The ground side of a mode: the last few frames, in the form its matcher reads."""

    def add(self, frame, odom: np.ndarray) -> None:
        """Add one ``bevloc.io.Frame`` (its rgb, depth, K, T_base_cam) at odometry pose ``odom`` (3,)."""
        ...

    def ready(self) -> bool:
        """Whether the window holds enough frames to register."""
        ...

    def __len__(self) -> int: ...


@runtime_checkable
class Matcher(Protocol):
    """Registers a mode's ground window against the aerial map around a prior."""

    def register(self, window: GroundWindow, prior: Estimate) -> Registration:
        """The registration of ``window`` around ``prior`` (its stamp, pose and covariance; the
        matcher chooses its search extent from the covariance). A registration refused before any
        scan carries no ``diagnostics.scan``."""
        ...

    def cache_stats(self) -> dict[str, int]:
        """``{"hits": ..., "misses": ...}``: aerial embeddings served from / added to the matcher's
        cache so far (0 and 0 for a matcher without one)."""
        ...


class StackBuffer:
    """Arrays kept between calls: a window's per-frame BEVs are stacked (and warped) at every
    registration, and a fresh array of that size each time costs hundreds of page faults (the
    allocator hands such blocks back to the system between calls). What ``array`` or ``stack``
    returns is overwritten by the next call: read it before calling again."""

    def __init__(self) -> None:
        self._buf: np.ndarray | None = None

    def array(self, shape: tuple[int, ...], dtype: npt.DTypeLike) -> np.ndarray:
        """The kept array, uninitialised; a new one when ``shape`` or ``dtype`` changes."""
        if self._buf is None or self._buf.shape != tuple(shape) or self._buf.dtype != np.dtype(dtype):
            self._buf = np.empty(shape, dtype)
        return self._buf

    def stack(self, arrays: Sequence[np.ndarray]) -> np.ndarray:
        """``np.stack(arrays)``, written into the kept array."""
        first = np.asarray(arrays[0])
        return np.stack(arrays, out=self.array((len(arrays), *first.shape), first.dtype))
