"""``Localizer``: one frame in, one fused pose out — the loop a robot runs, and the CLI's core.

Per frame: the odometry increment (the bag's odometry, else the built-in RGB-D visual odometry)
becomes a keyframe of the GTSAM graph together with any GPS fix the schedule allows; the frame is
added to the mode's ground window (``bevloc.matching.GroundWindow``); at the registration rate the
mode's ``Matcher`` registers the window around the current estimate (never the ground truth), and
the graph gates and adds the registration. The configuration the localizer runs is
``resolve_config``'s: every mode-dependent default filled in.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import OutOfBoundsError
from ..fusion import FusionConfig
from ..fusion.graph import FusionGraph
from ..io.frame import Frame
from ..maps import AerialMap
from ..matching.base import GroundWindow, Matcher
from ..matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from ..matching.learned import LearnedConfig, LearnedGround, LearnedMatcher, learned_temperature
from ..types import Estimate, Registration, ScanVolume

__all__ = ["LocalizerConfig", "Localizer", "StepResult", "load_localizer_config", "resolve_config", "LEARNED_CONFIRM_TRAVEL_M"]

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


def resolve_config(config: LocalizerConfig, mode: str, calibration: Mapping | None = None) -> LocalizerConfig:
    """The complete configuration a localizer in ``mode`` ("classical" or "learned") runs, with
    the defaults that depend on the mode or the checkpoint filled in:

    * ``fusion.confirm_travel_m`` None -> ``LEARNED_CONFIRM_TRAVEL_M`` in the learned mode, 0 (no
      motion confirmation) in the classical mode;
    * ``learned.temperature`` None -> the checkpoint's calibrated ``calibration["temperature"]``,
      else ``DEFAULT_TEMPERATURE`` (``learned_temperature``).

    Everything else is ``config`` as given."""
    fusion, learned = config.fusion, config.learned
    if fusion.confirm_travel_m is None:
        fusion = replace(fusion, confirm_travel_m=LEARNED_CONFIRM_TRAVEL_M if mode == "learned" else 0.0)
    if learned.temperature is None:
        learned = replace(learned, temperature=learned_temperature(learned, (calibration or {}).get("temperature")))
    return replace(config, fusion=fusion, learned=learned)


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
    the torch backend) selects the learned mode; None the classical mode. ``config`` is resolved
    (``resolve_config``) into ``self.config``."""

    def __init__(self, config: LocalizerConfig, aerial_map: AerialMap, model=None) -> None:
        self.map = aerial_map
        self.model = model
        backend = None
        if model is not None:
            from ..backends import as_backend

            backend = as_backend(model)
        self.config = config = resolve_config(config, self.mode, None if backend is None else backend.calibration)
        self.graph = FusionGraph(config.fusion, to_world=self._to_world)
        self.window: GroundWindow
        self.matcher: Matcher
        if backend is None:
            self.window = LocalBev(config.classical, min_frames=config.min_window_frames)  # the coloured BEV
            self.matcher = ClassicalMatcher(aerial_map, config.classical)
            self._window_stage = "colour_bev"  # the timing names of summary.json
        else:
            self.window = LearnedGround(backend)
            self.matcher = LearnedMatcher(aerial_map, backend, config.learned)
            self._window_stage = "ground_frame"
        self._vo = None
        #: the scanned volume of the latest registration that scanned one (for pictures), or None
        self.last_scan: ScanVolume | None = None
        self._checked_start = False
        self._times: dict[str, array] = {}  # stage -> seconds of each call (8 bytes a call)

    @property
    def mode(self) -> str:
        """"learned" with a model, else "classical"."""
        return "classical" if self.model is None else "learned"

    @property
    def last_volume(self) -> np.ndarray | None:
        """The correlation volume (R, U, V) of the latest scan, for pictures (or None)."""
        return None if self.last_scan is None else self.last_scan.volume

    def timings(self) -> dict[str, float]:
        """Median milliseconds per call of each stage so far."""
        return {k: round(float(np.median(v)) * 1e3, 3) for k, v in self._times.items() if v}

    def stage_seconds(self) -> dict[str, float]:
        """Wall seconds spent in each stage so far, summed over its calls (the caller that times
        ``step`` has the rest of it, ``loop_stages_ms``'s "step_other")."""
        return {k: sum(v) for k, v in self._times.items()}

    def _add_time(self, name: str, seconds: float) -> None:
        self._times.setdefault(name, array("d")).append(seconds)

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
        self._add_time(name, time.perf_counter() - t)
        return out

    def _check_start(self) -> None:
        """The first estimate must lie on the map (else the map or its CRS is wrong)."""
        self._checked_start = True
        p0 = self.graph.estimate()
        if not self.map.contains(np.array([[p0.x, p0.y]]))[0]:
            raise OutOfBoundsError(
                f"the initial pose ({p0.x:.1f}, {p0.y:.1f}) m lies outside the aerial map: {self.map.describe_bounds()} "
                "(wrong map for this bag, or a map in another CRS?)"
            )

    def _register(self) -> Registration:
        """Register the window around the current estimate, keeping the matcher's stage timings."""
        reg = self.matcher.register(self.window, self._timed("estimate", self.graph.estimate))
        for name, seconds in reg.diagnostics.seconds.items():
            self._add_time(name, seconds)
        if reg.diagnostics.scan is not None:
            self.last_scan = reg.diagnostics.scan
        return reg

    def step(self, frame: Frame) -> StepResult:
        """Process one frame: odometry, the graph, the window and, when due, a registration."""
        odom, odom_cov, inc_cov, fallback = self._timed("odometry", self._odometry, frame)
        key = self._timed("graph", self.graph.add_frame, frame.stamp, odom, odom_covariance=odom_cov, gps=frame.gps,
                          increment_covariance=inc_cov)
        self._timed(self._window_stage, self.window.add, frame, odom)
        if key is None:
            return StepResult(None, None, None, odom, fallback)
        if not self._checked_start:
            self._check_start()
        reg = status = None
        if self.window.ready() and self.graph.registration_due(frame.stamp):
            reg = self._register()
            status = self._timed("gate", self.graph.add_registration, reg).reason
        return StepResult(self._timed("estimate", self.graph.estimate), reg, status, odom, fallback)

    def save_volume_picture(self, path, title: str) -> None:
        """A picture of the latest scan's correlation volume (and what was matched)."""
        from ..maps.chips import cut_chips
        from .plots import plot_fine_volume, plot_volume

        scan = self.last_scan
        if scan is None:
            return
        if scan.frame == "body":  # a fine window: its scores at the window yaw over the aerial chip there
            chip = cut_chips(self.map, scan.chip_geometry, scan.center[None], scan.yaws[:1], scan.chip_geometry.size_px)[0]
            half = (scan.volume.shape[1] - 1) / 2 * scan.step_m
            plot_fine_volume(path, chip, scan.volume[0], half, title)
        else:
            colour, weight = scan.bev
            plot_volume(path, colour, weight, scan.volume, title)

    def smooth(self) -> list[Estimate]:
        """The batch (Levenberg-Marquardt) result over every keyframe so far."""
        return self.graph.smooth(covariances=False)
