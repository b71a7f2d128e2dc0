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

from ..errors import ConfigError, OutOfBoundsError
from ..fusion import FusionConfig
from ..fusion.graph import FusionGraph
from ..io.frame import Frame
from ..maps import AerialMap
from ..matching.base import GroundWindow, Matcher
from ..matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from ..matching.dense import DenseConfig, DenseMatcher
from ..matching.learned import LearnedConfig, LearnedGround, LearnedMatcher, learned_temperature
from ..types import Estimate, Registration, ScanVolume

__all__ = ["LocalizerConfig", "Localizer", "StepResult", "load_localizer_config", "resolve_config", "confirm_travel_for",
           "LEARNED_CONFIRM_TRAVEL_M", "COMBINED_INNOVATION_WINDOW", "MODES"]

#: the localization modes: the classical registration alone, the learned one alone, or both, each
#: registration entering the graph through its own motion confirmation and the shared gate; or
#: the dense one (``bevloc.matching.dense``: learned features on the classical window, beyond the paper)
MODES = ("classical", "learned", "combined", "dense")

#: the combined mode's ``FusionConfig.innovation_window`` when the config leaves it None (the
#: classical and learned modes: 0, off); chosen on the real development places (README "Modes on
#: real imagery")
COMBINED_INNOVATION_WINDOW = 20

#: the learned mode's ``FusionConfig.confirm_travel_m`` when the config leaves it None: its
#: registrations can lock onto one place of the map (a trail junction) while the robot drives on
#: (classical registrations do not, and are used at once)
LEARNED_CONFIRM_TRAVEL_M = 5.0


@dataclass(frozen=True)
class LocalizerConfig:
    """What the localizer runs: the classical, learned or dense registration, and the fusion."""

    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    learned: LearnedConfig = field(default_factory=LearnedConfig)
    dense: DenseConfig = field(default_factory=DenseConfig)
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


def confirm_travel_for(config: LocalizerConfig, source: str) -> float:
    """The motion-confirmation travel of registrations from ``source`` ("classical" or "learned"):
    ``fusion.confirm_travel_m`` when set, else ``LEARNED_CONFIRM_TRAVEL_M`` for the learned
    matcher and 0 (used at once) for the classical one."""
    given = config.fusion.confirm_travel_m
    return given if given is not None else LEARNED_CONFIRM_TRAVEL_M if source == "learned" else 0.0


def resolve_config(config: LocalizerConfig, mode: str, calibration: Mapping | None = None) -> LocalizerConfig:
    """The complete configuration a localizer in ``mode`` (one of ``MODES``) runs, with the
    defaults that depend on the mode or the checkpoint filled in:

    * ``fusion.confirm_travel_m`` None -> ``confirm_travel_for(config, mode)`` in the classical and
      learned modes; the combined mode keeps None, as each of its sources has its own
      (``confirm_travel_for``);
    * ``fusion.innovation_window`` None -> ``COMBINED_INNOVATION_WINDOW`` in the combined mode, 0
      (off) in the others;
    * ``learned.temperature`` None -> the checkpoint's calibrated ``calibration["temperature"]``,
      else ``DEFAULT_TEMPERATURE`` (``learned_temperature``).

    Everything else is ``config`` as given."""
    fusion, learned = config.fusion, config.learned
    if mode not in MODES:
        raise ConfigError(f"mode: expected one of {MODES}, got {mode!r}")
    if fusion.innovation_window is None:
        fusion = replace(fusion, innovation_window=COMBINED_INNOVATION_WINDOW if mode == "combined" else 0)
    if fusion.confirm_travel_m is None and mode != "combined":
        fusion = replace(fusion, confirm_travel_m=confirm_travel_for(config, mode))
    if learned.temperature is None:
        learned = replace(learned, temperature=learned_temperature(learned, (calibration or {}).get("temperature")))
    return replace(config, fusion=fusion, learned=learned)


def _is_dense_net(model) -> bool:
    """Whether ``model`` is a dense-mode model (``DenseMatcherNet`` or ``OnnxDenseNet``)."""
    from ..models.dense_config import DENSE_KIND

    return getattr(model, "kind", None) == DENSE_KIND


@dataclass(frozen=True)
class StepResult:
    """What one ``step`` produced."""

    estimate: Estimate | None  #: fused pose (None until the initial pose is known)
    registration: Registration | None  #: the registration tried at this frame, if any (combined mode: an accepted one if any)
    registration_status: str | None  #: "ok" or why the matcher/gate refused it
    odom: np.ndarray  #: (3,) the odometry pose used (bag's or visual odometry's)
    vo_fallback: bool = False  #: True when visual odometry fell back to constant velocity
    #: every registration tried at this frame as (source, registration, status): one per matcher
    registrations: tuple[tuple[str, Registration, str], ...] = ()
    registration_source: str | None = None  #: the source of ``registration``


@dataclass
class _Source:
    """One matcher of the localizer with its ground window."""

    name: str  #: "classical" or "learned"
    window: GroundWindow
    matcher: Matcher
    stage: str  #: the timing name of ``window.add`` in summary.json
    confirm_travel_m: float  #: its registrations' motion confirmation (``confirm_travel_for``)


class Localizer:
    """``Localizer(config, aerial_map, model=None, mode=None)``; call ``step(frame)`` for each frame
    in time order. ``model``: an ``EmbeddingBackend`` of ``bevloc.backends`` (or a ``BEVLocModel``,
    run by the torch backend), or in the dense mode a ``DenseMatcherNet`` (``bevloc.models.dense``) or an
    ``OnnxDenseNet`` (``bevloc.backends.dense_onnx``).
    ``mode`` (``MODES``; None: "dense" with a ``DenseMatcherNet``, "learned" with another model,
    else "classical"): "combined" runs the classical matcher and the model's (the learned chip
    matcher, or the dense one with a dense model), so it needs a model, and "classical" takes
    none. ``config`` is resolved (``resolve_config``) into ``self.config``."""

    def __init__(self, config: LocalizerConfig, aerial_map: AerialMap, model=None, mode: str | None = None) -> None:
        self.map = aerial_map
        self.model = model
        is_dense = _is_dense_net(model)
        self.mode = ("classical" if model is None else "dense" if is_dense else "learned") if mode is None else mode
        if self.mode not in MODES:
            raise ConfigError(f"mode: expected one of {MODES}, got {mode!r}")
        if (model is None) != (self.mode == "classical"):
            raise ConfigError(f"the {self.mode} mode {'takes no' if model is not None else 'needs a'} model")
        if is_dense and self.mode not in ("dense", "combined"):
            raise ConfigError(f"the {self.mode} mode cannot run a dense model (use --mode dense or combined)")
        if self.mode == "dense" and not is_dense:
            raise ConfigError("the dense mode needs a dense model (bevloc train-dense)")
        backend = None
        if model is not None and not is_dense:
            from ..backends import as_backend

            backend = as_backend(model)
        self.config = config = resolve_config(config, self.mode, None if backend is None else backend.calibration)
        self.graph = FusionGraph(config.fusion, to_world=self._to_world)
        #: the matchers, in the order they register (classical first)
        self.sources: list[_Source] = []
        if self.mode in ("classical", "combined"):
            self.sources.append(_Source("classical", LocalBev(config.classical, min_frames=config.min_window_frames),
                                        ClassicalMatcher(aerial_map, config.classical), "colour_bev",
                                        confirm_travel_for(config, "classical")))
        if is_dense:  # its own window: the dense grid is coarser than the classical one
            self.sources.append(_Source("dense", LocalBev(config.dense, min_frames=config.min_window_frames),
                                        DenseMatcher(aerial_map, model, config.dense),
                                        "colour_bev" if self.mode == "dense" else "dense_bev",
                                        confirm_travel_for(config, "dense")))
        if backend is not None:
            self.sources.append(_Source("learned", LearnedGround(backend), LearnedMatcher(aerial_map, backend, config.learned),
                                        "ground_frame", confirm_travel_for(config, "learned")))
        #: the last source's window and matcher (the learned one when there is one)
        self.window: GroundWindow = self.sources[-1].window
        self.matcher: Matcher = self.sources[-1].matcher
        self._vo = None
        #: the scanned volume of the latest registration that scanned one (for pictures; combined
        #: mode: of the registration ``StepResult.registration`` shows when it scanned), or None
        self.last_scan: ScanVolume | None = None
        self.last_scan_source: str | None = None  #: the source ("classical", "dense", ...) of ``last_scan``
        self._checked_start = False
        self._times: dict[str, array] = {}  # stage -> seconds of each call (8 bytes a call)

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

    def stage_calls(self) -> dict[str, np.ndarray]:
        """Seconds of every call of each stage so far, in call order (a copy)."""
        return {k: np.frombuffer(v, dtype=np.float64).copy() for k, v in self._times.items()}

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

    def _match(self, src: _Source, prior: Estimate) -> Registration:
        """Register ``src``'s window around ``prior``, keeping the matcher's stage timings."""
        reg = src.matcher.register(src.window, prior)
        for name, seconds in reg.diagnostics.seconds.items():
            self._add_time(name, seconds)
        return reg

    def _offer(self, srcs: list[_Source], regs: list[Registration]) -> tuple[tuple[str, Registration, str], ...]:
        """Offer one frame's registrations to the graph, cross-checked against each other
        (``FusionGraph.cross_check``) when several matchers made them; (source, registration, the
        graph's verdict) each."""
        conflicts = self._timed("gate", self.graph.cross_check, [(r, s.name) for s, r in zip(srcs, regs)]) if len(regs) > 1 else [None]
        return tuple((s.name, r, self._timed("gate", self.graph.add_registration, r, s.name, s.confirm_travel_m, c).reason)
                     for s, r, c in zip(srcs, regs, conflicts))

    def step(self, frame: Frame) -> StepResult:
        """Process one frame: odometry, the graph, the windows and, when due, the registrations
        (all sources against the same prior: the estimate before this frame's registrations,
        then cross-checked against each other and offered to the graph)."""
        odom, odom_cov, inc_cov, fallback = self._timed("odometry", self._odometry, frame)
        key = self._timed("graph", self.graph.add_frame, frame.stamp, odom, odom_covariance=odom_cov, gps=frame.gps,
                          increment_covariance=inc_cov)
        for src in self.sources:
            self._timed(src.stage, src.window.add, frame, odom)
        if key is None:
            return StepResult(None, None, None, odom, fallback)
        if not self._checked_start:
            self._check_start()
        tried: tuple[tuple[str, Registration, str], ...] = ()
        ready = [s for s in self.sources if s.window.ready()]
        if ready and self.graph.registration_due(frame.stamp):
            prior = self._timed("estimate", self.graph.estimate)
            tried = self._offer(ready, [self._match(s, prior) for s in ready])
        shown = next((t for t in tried if t[2] == "ok"), tried[-1] if tried else (None, None, None))
        scans = [(t[0], t[1].diagnostics.scan) for t in (shown, *tried) if t[1] is not None and t[1].diagnostics.scan is not None]
        if scans:  # the shown registration's scan, else another one of this frame's
            self.last_scan_source, self.last_scan = scans[0]
        return StepResult(self._timed("estimate", self.graph.estimate), shown[1], shown[2], odom, fallback, tried, shown[0])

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
            plot_volume(path, colour, weight, scan.volume, title, "dot score" if self.last_scan_source == "dense" else "NCC")

    def smooth(self) -> list[Estimate]:
        """The batch (Levenberg-Marquardt) result over every keyframe so far."""
        return self.graph.smooth(covariances=False)
