"""The mode interfaces (``bevloc.matching.base``): both matchers and both ground windows satisfy
them, a fake matcher drives the ``Localizer``, and ``resolve_config`` fills the mode defaults."""

from dataclasses import replace

import numpy as np
import pytest

from bevloc.fusion import FusionConfig
from bevloc.io.frame import Frame
from bevloc.errors import ConfigError
from bevloc.localize.localizer import COMBINED_INNOVATION_WINDOW, LEARNED_CONFIRM_TRAVEL_M, Localizer, LocalizerConfig, confirm_travel_for, resolve_config
from bevloc.maps import AerialMap
from bevloc.matching.base import GroundWindow, Matcher, StackBuffer
from bevloc.matching.classical import ClassicalConfig, ClassicalMatcher, LocalBev
from bevloc.matching.learned import DEFAULT_TEMPERATURE, LearnedConfig
from bevloc.types import Registration, RegistrationDiagnostics, ScanVolume


def _map(size: int = 400) -> AerialMap:
    rng = np.random.default_rng(0)
    return AerialMap(image=rng.integers(0, 256, (size, size, 3), dtype=np.uint8), resolution=0.3, top_left=(0.0, size * 0.3))


def _frame(k: int, odom) -> Frame:
    return Frame(stamp=0.1 * k, rgb=np.zeros((8, 8, 3), np.uint8), depth=np.ones((8, 8), np.float32), K=np.eye(3), D=np.zeros(5),
                 T_base_cam=np.eye(4), odom=np.asarray(odom, float), odom_pose=None, odom_covariance=None, gps=None, index=k)


class FakeWindow:
    """A ground window that only counts frames."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, np.ndarray]] = []

    def add(self, frame, odom) -> None:
        self.frames.append((frame.stamp, np.asarray(odom)))

    def ready(self) -> bool:
        return len(self.frames) >= 2

    def __len__(self) -> int:
        return len(self.frames)


class FakeMatcher:
    """Registers 0.5 m east of the prior, with a stage time and a scanned volume."""

    def __init__(self) -> None:
        self.calls: list[tuple[object, object]] = []

    def register(self, window, prior) -> Registration:
        self.calls.append((window, prior))
        scan = ScanVolume(np.zeros((1, 3, 3)), "map", np.array([prior.x, prior.y]), np.array([prior.yaw]), 1.0, bev=(np.zeros((3, 4, 4)), np.ones((4, 4))))
        return Registration(prior.stamp, prior.x + 0.5, prior.y, prior.yaw, np.eye(2) * 0.25, None, 1.0, True, "ok",
                            diagnostics=RegistrationDiagnostics(seconds={"register": 0.002}, scan=scan))

    def cache_stats(self) -> dict[str, int]:
        return {"hits": 0, "misses": 0}


def test_both_matchers_and_windows_satisfy_the_protocols():
    torch = pytest.importorskip("torch")  # noqa: F841 - the learned side needs a model
    from bevloc.matching.learned import LearnedGround, LearnedMatcher
    from bevloc.models import ModelConfig
    from bevloc.models.model import BEVLocModel

    m = _map()
    model = BEVLocModel(ModelConfig.small()).eval()
    assert isinstance(ClassicalMatcher(m, ClassicalConfig()), Matcher)
    assert isinstance(LearnedMatcher(m, model), Matcher)
    assert isinstance(LocalBev(ClassicalConfig()), GroundWindow)
    assert isinstance(LearnedGround(model), GroundWindow)
    assert isinstance(FakeMatcher(), Matcher) and isinstance(FakeWindow(), GroundWindow)


def test_a_fake_matcher_drives_the_localizer():
    m = _map()
    start = (60.0, 60.0)
    cfg = LocalizerConfig(fusion=FusionConfig(gps_mode="none", initial_position=start, initial_yaw=0.0, registration_rate_hz=5.0))
    loc = Localizer(cfg, m)
    loc.window = loc.sources[0].window = FakeWindow()
    loc.matcher = loc.sources[0].matcher = FakeMatcher()
    results = [loc.step(_frame(k, [0.1 * k, 0.0, 0.0])) for k in range(10)]
    assert len(loc.window) == 10  # every frame reaches the window
    regs = [r for r in results if r.registration is not None]
    assert len(regs) == len(loc.matcher.calls) >= 2  # from the second frame (ready), at 5 Hz
    assert results[0].registration is None
    for r, (window, prior) in zip(regs, loc.matcher.calls):
        assert window is loc.window and prior.stamp == r.registration.stamp
        assert r.registration_status == "ok"
    assert "register" in loc.timings() and "colour_bev" in loc.timings()
    calls = loc.stage_calls()  # every call, in order: once a frame for the window, once a registration for the matcher
    assert len(calls["colour_bev"]) == 10 and len(calls["register"]) == len(regs)
    assert np.all(calls["graph"] >= 0) and calls["graph"].sum() == pytest.approx(loc.stage_seconds()["graph"])
    assert loc.last_scan is regs[-1].registration.diagnostics.scan
    assert loc.last_volume.shape == (1, 3, 3)
    e = results[-1].estimate
    assert e.x > start[0] + 0.9  # odometry plus the pull of the registrations east


class StuckMatcher(FakeMatcher):
    """Registers confidently at one fixed place, wherever the robot is."""

    def register(self, window, prior) -> Registration:
        self.calls.append((window, prior))
        return Registration(prior.stamp, 40.0, 80.0, 0.0, np.eye(2) * 0.04, None, 1.0, True, "ok",
                            diagnostics=RegistrationDiagnostics(seconds={"register": 0.001}))


def test_the_combined_mode_gates_each_source_on_its_own():
    from bevloc.localize.localizer import _Source

    m = _map()
    start = (60.0, 60.0)
    fusion = FusionConfig(gps_mode="none", initial_position=start, initial_yaw=0.0, registration_rate_hz=5.0,
                          cross_check_probability=None)  # the cross-check: the next test
    loc = Localizer(LocalizerConfig(fusion=fusion), m)
    good, stuck = FakeMatcher(), StuckMatcher()
    loc.sources = [_Source("classical", FakeWindow(), good, "colour_bev", 0.0), _Source("learned", FakeWindow(), stuck, "ground_frame", 5.0)]
    results = [loc.step(_frame(k, [0.1 * k, 0.0, 0.0])) for k in range(40)]
    tried = [r for r in results if r.registrations]
    assert tried and all([s for s, _, _ in r.registrations] == ["classical", "learned"] for r in tried)
    for r in tried:  # both registered against the same prior, and the accepted one is shown
        (_, prior_a), (_, prior_b) = good.calls[tried.index(r)], stuck.calls[tried.index(r)]
        assert prior_a is prior_b
        assert r.registration_source == "classical" and r.registration_status == "ok"
    by_source = {s: [x for x in loc.graph.registrations if x.source == s] for s in ("classical", "learned")}
    assert all(x.accepted and x.covariance is not None for x in by_source["classical"])
    assert not any(x.accepted for x in by_source["learned"])  # 20+ m off: gated, or held and never confirmed
    e = results[-1].estimate
    assert abs(e.y - start[1]) < 0.5 and e.x > start[0] + 3.0  # the stuck registrations did not pull it


def test_the_combined_mode_keeps_a_disagreeing_pair_out():
    """With the cross-check (the default), the stuck matcher's registrations, 20+ m from the good
    ones of the same frames, keep both out of the graph."""
    from bevloc.localize.localizer import _Source

    m = _map()
    start = (60.0, 60.0)
    cfg = LocalizerConfig(fusion=FusionConfig(gps_mode="none", initial_position=start, initial_yaw=0.0, registration_rate_hz=5.0))
    loc = Localizer(cfg, m)
    good, stuck = FakeMatcher(), StuckMatcher()
    loc.sources = [_Source("classical", FakeWindow(), good, "colour_bev", 0.0), _Source("learned", FakeWindow(), stuck, "ground_frame", 5.0)]
    results = [loc.step(_frame(k, [0.1 * k, 0.0, 0.0])) for k in range(40)]
    tried = [r for r in results if r.registrations]
    assert tried and all(st.startswith("conflict: disagrees with") for r in tried for _, _, st in r.registrations)
    assert loc.graph.stats()["registration_outcomes"] == {"conflict": 2 * len(tried)}
    e = results[-1].estimate
    assert abs(e.y - start[1]) < 0.5 and e.x > start[0] + 3.0  # odometry alone carried it


def test_modes_and_their_models():
    m = _map()
    with pytest.raises(ConfigError, match="needs a model"):
        Localizer(LocalizerConfig(), m, None, mode="combined")
    with pytest.raises(ConfigError, match="mode"):
        Localizer(LocalizerConfig(), m, None, mode="both")
    assert Localizer(LocalizerConfig(), m).mode == "classical"
    combined = resolve_config(LocalizerConfig(), "combined")
    assert combined.fusion.confirm_travel_m is None  # per source
    assert combined.fusion.innovation_window == COMBINED_INNOVATION_WINDOW
    assert resolve_config(LocalizerConfig(), "learned").fusion.innovation_window == 0
    assert resolve_config(LocalizerConfig(fusion=FusionConfig(innovation_window=5)), "combined").fusion.innovation_window == 5
    assert confirm_travel_for(LocalizerConfig(), "learned") == LEARNED_CONFIRM_TRAVEL_M
    assert confirm_travel_for(LocalizerConfig(), "classical") == 0.0
    assert confirm_travel_for(LocalizerConfig(fusion=FusionConfig(confirm_travel_m=3.0)), "classical") == 3.0


def test_mode_from_the_command_line():
    import argparse

    from bevloc.localize.run import DEFAULT_MODE, mode_from_args

    ns = argparse.Namespace
    assert mode_from_args(ns(mode=None, classical=False, checkpoint=None)) == DEFAULT_MODE == "combined"
    assert mode_from_args(ns(mode=None, classical=False, checkpoint="m.safetensors")) == "learned"
    assert mode_from_args(ns(mode=None, classical=True, checkpoint=None)) == "classical"
    assert mode_from_args(ns(mode="combined", classical=False, checkpoint="m.safetensors")) == "combined"
    with pytest.raises(ConfigError, match="contradicts"):
        mode_from_args(ns(mode="learned", classical=True, checkpoint=None))
    with pytest.raises(ConfigError, match="no model"):
        mode_from_args(ns(mode="classical", classical=False, checkpoint="m.safetensors"))


def test_resolve_config_fills_the_mode_defaults():
    base = LocalizerConfig()
    learned = resolve_config(base, "learned", {"temperature": 0.042})
    assert learned.fusion.confirm_travel_m == LEARNED_CONFIRM_TRAVEL_M and learned.learned.temperature == 0.042
    classical = resolve_config(base, "classical")
    assert classical.fusion.confirm_travel_m == 0.0 and classical.learned.temperature == DEFAULT_TEMPERATURE
    given = replace(base, fusion=FusionConfig(confirm_travel_m=7.0), learned=LearnedConfig(temperature=0.2))
    out = resolve_config(given, "learned", {"temperature": 0.042})
    assert out.fusion.confirm_travel_m == 7.0 and out.learned.temperature == 0.2
    assert resolve_config(base, "learned", {}).learned.temperature == DEFAULT_TEMPERATURE
    assert out.classical == base.classical and out.min_window_frames == base.min_window_frames


def test_learned_search_windows_that_reach_past_the_map_edge_are_left_out():
    """Near the map's edge the fine lattice of a window can reach past it: such a window is left
    out, and a registration with none left is refused (it raised OutOfBoundsError before)."""
    pytest.importorskip("torch")
    from bevloc.matching.learned import LearnedMatcher
    from bevloc.models import ModelConfig
    from bevloc.models.model import BEVLocModel

    m = _map()  # 120 m x 120 m
    model = BEVLocModel(ModelConfig.small()).eval()
    matcher = LearnedMatcher(m, model, LearnedConfig(coarse="tracking"))
    d = model.cfg.ground.embedding_dim
    e_g = np.ones(d, np.float32) / np.sqrt(d)
    edge = np.array([0.5, 60.0])  # on the map, half a metre from its west edge
    wins, how = matcher.windows(e_g, edge, 0.0, prior_sigma=0.5)
    assert how == "tracking" and wins == []
    reg = matcher.assess(1.0, wins, how, 1.0, edge, 0.0)
    assert not reg.accepted and reg.reason == "no search window lies on the map"
    inside = matcher.windows(e_g, np.array([60.0, 60.0]), 0.0, prior_sigma=0.5)[0]
    assert len(inside) == 1


def test_stack_buffer_equals_np_stack_and_keeps_its_buffer():
    rng = np.random.default_rng(3)
    buf = StackBuffer()
    arrays = [rng.normal(size=(4, 5, 6)).astype(np.float32) for _ in range(3)]
    first = buf.stack(arrays)
    np.testing.assert_array_equal(first, np.stack(arrays))
    arrays[0] = arrays[0] + 1.0
    second = buf.stack(arrays)
    assert second is first  # the same memory, overwritten
    np.testing.assert_array_equal(second, np.stack(arrays))
    # a window still filling up (fewer frames), or another dtype: a new buffer of that shape
    short = buf.stack(arrays[:2])
    assert short.shape == (2, 4, 5, 6) and short is not first
    np.testing.assert_array_equal(buf.stack([a.astype(np.float64) for a in arrays]), np.stack(arrays).astype(np.float64))
