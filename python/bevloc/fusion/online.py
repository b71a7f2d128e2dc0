"""The online solver behind ``FusionGraph``: iSAM2 over a fixed time lag, or unbounded.

``OnlineSmoother`` offers the part of ``gtsam.ISAM2``'s interface that ``FusionGraph`` reads
(``update``, ``calculateEstimate``, ``calculateEstimatePose2``, ``marginalCovariance``), so the
graph does not care which of the two runs behind it (``FusionConfig.online_lag_s``):

* ``online_lag_s=None``: a plain ``gtsam.ISAM2`` that keeps every keyframe. Its Bayes tree, and
  the cost of an update, grow with the drive (``benchmarks/bench_fusion.py --hours 1``: from 1.1
  to 10.6 ms per frame over an hour at 10 Hz, where the lagged solver stays at ~1.9 ms).
* ``online_lag_s=L`` (s): ``gtsam.IncrementalFixedLagSmoother``. Keyframes stamped more than
  ``L`` before the newest keyframe are marginalised out: their factors are replaced by a Gaussian
  (linear) factor on the keyframes still in the window, so their linearisation point is frozen from
  then on and the solver keeps about ``L * frame rate`` variables, whatever the length of the drive.

Conventions:

* Keys are keyframe indices ``0, 1, 2, ...`` and their stamps (``stamps[k]``, s) increase with the
  key, so the keys that have left the window are always a prefix ``0 .. n_marginalised - 1``.
* Keys leave in blocks: once the oldest key in the window is ``(1 + BLOCK_FRACTION) * L`` older
  than the newest, every key older than ``L`` leaves in that update, so the window spans ``L`` to
  ``1.1 L``. The smoother is given the key itself as each key's "timestamp" and its lag is set per
  update so that exactly the chosen keys leave (no rounding of large unix stamps).
* Just before the update that marginalises a key, its estimate and its marginal covariance (body
  frame, gtsam's convention, as ``ISAM2.marginalCovariance``) are stored, and reads of that key
  answer with them from then on: what the online solver knew of it then (everything up to the
  previous keyframe), without the smoothing by later measurements an unbounded iSAM2 would add.
  ``calculateEstimate()`` returns every key, the stored ones included (``smooth()`` starts from it).
* A factor on a key that has already left the window (a held registration that a later one
  confirms after a long stop, say) cannot join the online solver: it is left out of it and
  counted in ``n_late_factors``; ``FusionGraph`` keeps it for the batch pass all the same.
* ``ISAM2Params.findUnusedFactorSlots`` is set with a lag, so the slots of marginalised factors are
  reused and the factor list stays bounded too.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import gtsam
import numpy as np

from .config import FusionConfig, IsamConfig

__all__ = ["BLOCK_FRACTION", "OnlineSmoother", "isam2_params"]

#: keys leave the window in blocks, once the oldest is ``(1 + BLOCK_FRACTION) * lag`` old: the
#: marginal covariance of the deepest key in the Bayes tree costs O(window) (gtsam recomputes the
#: shortcuts to the root after each update) and the others of its block then come from the cache
BLOCK_FRACTION = 0.1


def isam2_params(cfg: IsamConfig) -> gtsam.ISAM2Params:
    """``gtsam.ISAM2Params`` from the configured solver settings."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(cfg.relinearize_threshold)
    params.relinearizeSkip = cfg.relinearize_skip
    params.setFactorization(cfg.factorization)
    params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(cfg.wildfire_threshold))
    params.enablePartialRelinearizationCheck = cfg.partial_relinearization_check
    return params


class OnlineSmoother:
    """iSAM2 over the last ``config.online_lag_s`` seconds of keyframes (module doc).

    ``stamps``: the stamp of each key (s), a sequence the caller appends to; every key given to
    ``update`` must have its stamp there by then.
    """

    def __init__(self, config: FusionConfig, stamps: Sequence[float]) -> None:
        self.lag_s = config.online_lag_s
        self._stamps = stamps
        params = isam2_params(config.isam)
        if self.lag_s is None:
            self._solver = gtsam.ISAM2(params)
        else:
            params.findUnusedFactorSlots = True
            self._solver = gtsam.IncrementalFixedLagSmoother(float(self.lag_s), params)
        self.n_marginalised = 0  #: keys 0 .. n_marginalised - 1 have left the window
        self.n_late_factors = 0  #: factors left out because a key of theirs had left the window
        self._stored = np.empty((0, 12))  # per marginalised key: x, y, theta, the 3 x 3 covariance
        self._newest = 0.0  # the newest key given to the solver

    # ------------------------------------------------------------------------ ISAM2's interface
    def update(self, factors: gtsam.NonlinearFactorGraph | None = None, values: gtsam.Values | None = None) -> None:
        """Add factors and new keys' initial values, and update the estimate."""
        factors = gtsam.NonlinearFactorGraph() if factors is None else factors
        values = gtsam.Values() if values is None else values
        if self.lag_s is None:
            self._solver.update(factors, values)
            return
        factors = self._in_window(factors)  # factors on keys this update marginalises still count
        keys = sorted(int(k) for k in values.keys())
        end = self.n_marginalised  # keys before this leave the window in this update
        if keys:
            cut = self._stamps[keys[-1]] - self.lag_s
            if self._stamps[self.n_marginalised] < cut - BLOCK_FRACTION * self.lag_s:
                end = min(bisect.bisect_left(self._stamps, cut, lo=self.n_marginalised), keys[0])
            self._store(end)
        # the solver's timestamps are the keys themselves, so that the lag in keys cuts exactly at ``end``
        newest = float(keys[-1]) if keys else self._newest
        self._newest = newest
        self._solver.setSmootherLag(newest - end + 0.5)
        self._solver.update(factors, values, {k: float(k) for k in keys})

    def calculateEstimate(self) -> gtsam.Values:  # noqa: N802 (gtsam's name)
        """Every key's estimate: the window's current one, and the stored one of the keys before it."""
        values = self._solver.calculateEstimate()
        for k in range(self.n_marginalised):
            values.insert(k, gtsam.Pose2(*self._stored[k, :3]))
        return values

    def calculateEstimatePose2(self, key: int) -> gtsam.Pose2:  # noqa: N802
        """The estimate of ``key`` (the stored one once it has left the window)."""
        if key < self.n_marginalised:
            return gtsam.Pose2(*self._stored[key, :3])
        return self._solver.calculateEstimatePose2(key)

    def marginalCovariance(self, key: int) -> np.ndarray:  # noqa: N802
        """Marginal covariance (3, 3) of ``key`` in its body frame (the stored one once it has left)."""
        if key < self.n_marginalised:
            return self._stored[key, 3:].reshape(3, 3).copy()
        return self._solver.marginalCovariance(key)

    # ------------------------------------------------------------------------ bookkeeping
    def window_size(self) -> int:
        """Variables in the online solver (every key with ``online_lag_s=None``)."""
        isam = self._solver if self.lag_s is None else self._solver.getISAM2()
        return int(isam.getLinearizationPoint().size())

    def factor_count(self) -> int:
        """Factors in the online solver (linear marginals of the keys that left included)."""
        isam = self._solver if self.lag_s is None else self._solver.getISAM2()
        return int(isam.getFactorsUnsafe().nrFactors())

    def stats(self) -> dict:
        """Counters for ``FusionGraph.stats()``."""
        return {"online_lag_s": self.lag_s, "marginalised_keys": self.n_marginalised, "late_factors": self.n_late_factors}

    def _store(self, end: int) -> None:
        """Keep the estimate and marginal of keys ``n_marginalised .. end - 1`` before they leave."""
        if end <= self.n_marginalised:
            return
        if end > len(self._stored):
            grown = np.empty((max(end, 2 * len(self._stored), 256), 12))
            grown[: self.n_marginalised] = self._stored[: self.n_marginalised]
            self._stored = grown
        for k in range(self.n_marginalised, end):
            p = self._solver.calculateEstimatePose2(k)
            self._stored[k, :3] = (p.x(), p.y(), p.theta())
            self._stored[k, 3:] = self._solver.marginalCovariance(k).ravel()
        self.n_marginalised = end

    def _in_window(self, factors: gtsam.NonlinearFactorGraph) -> gtsam.NonlinearFactorGraph:
        """``factors`` without those on a key that has left the window (counted)."""
        late = {i for i in range(factors.size()) if min(factors.at(i).keys()) < self.n_marginalised}
        if not late:
            return factors
        self.n_late_factors += len(late)
        kept = gtsam.NonlinearFactorGraph()
        for i in range(factors.size()):
            if i not in late:
                kept.add(factors.at(i))
        return kept
