"""``Localizer``: one frame in, one fused pose out — the loop a robot runs, and the CLI's core.

Per frame: the odometry increment (the bag's odometry, else the built-in RGB-D visual odometry)
becomes a keyframe of the GTSAM graph together with any GPS fix the schedule allows; the frame is
added to the local BEV; at the registration rate the matcher registers the BEV around the current
estimate (never the ground truth), and the graph gates and adds the registration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import OutOfBoundsError
from ..fusion import FusionConfig, FusionGraph
from ..io.frame import Frame
from ..maps import AerialMap
from ..matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from ..matching.learned import LearnedConfig, LearnedGround, LearnedMatcher
from ..types import Estimate, Registration

__all__ = ["LocalizerConfig", "Localizer", "StepResult", "load_localizer_config", "LEARNED_CONFIRM_TRAVEL_M"]

#: the learned mode's ``FusionConfig.confirm_travel_m`` when the config leaves it None: its
#: registrations can lock onto one place of the map (a trail junction) while the robot drives on
#: (classical registrations do not, and are used at once)
LEARNED_CONFIRM_TRAVEL_M = 5.0


@dataclass(frozen=True)
class LocalizerConfig:
    """What the localizer runs: the classical or learned registration, and the fusion."""

    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    learned: LearnedConfig = field(default_factory=LearnedConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    min_window_frames: int = 3  #: frames in the local BEV before the first registration


def load_localizer_config(path=None, preset: str | None = None) -> LocalizerConfig:
    """A LocalizerConfig: the named preset (``bevloc.config.preset_names()``; None = the defaults)
    with a YAML/JSON file of partial overrides on top, nested like the dataclasses
    (``{learned: {top_k: 5}, fusion: {registration_rate_hz: 2}}``); unknown keys and unknown
    preset names raise ConfigError."""
    from ..config import from_dict, merge_overrides, read_overrides, read_preset, to_dict

    tree = to_dict(LocalizerConfig())
    if preset is not None:
        tree = merge_overrides(tree, read_preset(preset))
    if path is not None:
        tree = merge_overrides(tree, read_overrides(path))
    return from_dict(LocalizerConfig, tree, "config")


@dataclass(frozen=True)
class StepResult:
    """What one ``step`` produced."""

    estimate: Estimate | None  #: fused pose (None until the initial pose is known)
    registration: Registration | None  #: the registration tried at this frame, if any
    registration_status: str | None  #: "ok" or why the matcher/gate refused it
    odom: np.ndarray  #: (3,) the odometry pose used (bag's or visual odometry's)
    vo_fallback: bool = False  #: True when visual odometry fell back to constant velocity


class Localizer:
    """``Localizer(config, aerial_map, model=None)``; call ``step(frame)`` for each frame in time
    order. ``model`` (an ``EmbeddingBackend`` of ``bevloc.backends``, or a ``BEVLocModel``, run by
    the torch backend) selects the learned mode; None the classical mode."""

    def __init__(self, config: LocalizerConfig, aerial_map: AerialMap, model=None) -> None:
        self.config = config
        self.map = aerial_map
        self.model = model
        fusion = config.fusion
        if fusion.confirm_travel_m is None:
            fusion = replace(fusion, confirm_travel_m=LEARNED_CONFIRM_TRAVEL_M if model is not None else 0.0)
        self.graph = FusionGraph(fusion, to_world=self._to_world)
        self.bev = LocalBev(config.classical)  # the coloured BEV (classical matching; pictures in both modes)
        self.matcher: ClassicalMatcher | LearnedMatcher = ClassicalMatcher(aerial_map, config.classical)
        self.ground: LearnedGround | None = None
        if model is not None:
            from ..backends import as_backend

            backend = as_backend(model)
            self.ground = LearnedGround(backend)
            self.matcher = LearnedMatcher(aerial_map, backend, config.learned, temperature=backend.calibration.get("temperature"))
        self._vo = None
        #: classical mode: the (colour, weight) BEV the latest registration matched (for recordings)
        self.last_bev: tuple[np.ndarray, np.ndarray] | None = None
        self._checked_start = False
        self._times: dict[str, list[float]] = {}

    @property
    def mode(self) -> str:
        """"learned" with a model, else "classical"."""
        return "classical" if self.model is None else "learned"

    @property
    def last_volume(self):
        """The correlation volume (R, U, V) of the latest registration, for pictures (or None)."""
        return self.matcher.last_volume

    def timings(self) -> dict[str, float]:
        """Median milliseconds per call of each stage so far."""
        return {k: round(float(np.median(v)) * 1e3, 3) for k, v in self._times.items() if v}

    def _to_world(self, lat: float, lon: float) -> np.ndarray:
        return self.map.latlon_to_world(lat, lon).reshape(-1)[:2]

    def _odometry(self, frame: Frame) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, bool]:
        if frame.odom is not None:
            return frame.odom, frame.odom_covariance, None, False
        if self._vo is None:
            from ..vo import RgbdOdometry

            self._vo = RgbdOdometry(frame.K, frame.T_base_cam)
        step = self._vo.step(frame.stamp, frame.rgb, frame.depth)
        return step.odom, None, step.increment_covariance, bool(step.fallback)

    def _timed(self, name: str, fn, *args, **kwargs):
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        self._times.setdefault(name, []).append(time.perf_counter() - t)
        return out

    def step(self, frame: Frame) -> StepResult:
        odom, odom_cov, inc_cov, fallback = self._timed("odometry", self._odometry, frame)
        key = self._timed("graph", self.graph.add_frame, frame.stamp, odom, odom_covariance=odom_cov, gps=frame.gps,
                          increment_covariance=inc_cov)
        if self.ground is None:
            self._timed("colour_bev", self.bev.add, frame.rgb, frame.depth, frame.K, frame.T_base_cam, odom)
        else:
            self._timed("ground_frame", self.ground.add, frame.rgb, frame.depth, frame.K, frame.T_base_cam, odom)
        if key is None:
            return StepResult(None, None, None, odom, fallback)
        if not self._checked_start:
            self._checked_start = True
            p0 = self.graph.estimate()
            if not self.map.contains(np.array([[p0.x, p0.y]]))[0]:
                raise OutOfBoundsError(
                    f"the initial pose ({p0.x:.1f}, {p0.y:.1f}) m lies outside the aerial map: {self.map.describe_bounds()} "
                    "(wrong map for this bag, or a map in another CRS?)"
                )
        reg = status = None
        ready = self.ground.ready() if self.ground is not None else len(self.bev) >= self.config.min_window_frames
        if ready and self.graph.registration_due(frame.stamp):
            prior = self.graph.estimate()
            xy = np.array([prior.x, prior.y])
            if not self.map.contains(xy[None])[0]:
                reg = Registration.rejected(frame.stamp, xy, prior.yaw, "estimate outside the map")
            elif isinstance(self.matcher, LearnedMatcher):
                e_g = self._timed("ground_window", self.ground.embedding)
                reg = self._timed("register", self.matcher.register, frame.stamp, e_g, self.ground.coverage(), xy, prior.yaw,
                                  prior.covariance[:2, :2])
            else:
                colour, weight = self.last_bev = self.bev.render()
                radius, yaw_range = self.matcher.search_window(prior.covariance[:2, :2], float(prior.covariance[2, 2]))
                reg = self._timed("register", self.matcher.register, frame.stamp, colour, weight, xy, prior.yaw, radius, yaw_range)
            status = self.graph.add_registration(reg).reason
        return StepResult(self.graph.estimate(), reg, status, odom, fallback)

    def save_volume_picture(self, path, title: str) -> None:
        """A picture of the latest registration's correlation volume (and what was matched)."""
        from .plots import plot_fine_volume, plot_volume

        if isinstance(self.matcher, LearnedMatcher):
            w = self.matcher.last_window
            if w is None:
                return
            chip = self.matcher._chips(w.center[None], w.yaws[:1], self.matcher.geometry.size_px)[0]
            half = (w.scores.shape[1] - 1) / 2 * self.matcher.cfg.fine_step_m
            plot_fine_volume(path, chip, w.scores[0], half, title)
        elif self.matcher.last_volume is not None and len(self.bev):
            colour, weight = self.bev.render()
            plot_volume(path, colour, weight, self.matcher.last_volume, title)

    def smooth(self) -> list[Estimate]:
        """The batch (Levenberg-Marquardt) result over every keyframe so far."""
        return self.graph.smooth(covariances=False)
