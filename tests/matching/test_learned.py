"""The learned coarse-to-fine matcher: dense fine scores against the paper's chip scores, the
fusion of the windows into a registration, and the learned mode of ``bevloc localize``."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module
from torch import nn

from bevloc import _core
from bevloc.cli import main
from bevloc.errors import CheckpointError
from bevloc.maps import AerialMap
from bevloc.matching.learned import FineWindow, LearnedConfig, LearnedMatcher
from bevloc.models import ModelConfig
from bevloc.models.model import BEVLocModel


def _map(seed: int = 0, size: int = 600) -> AerialMap:
    rng = np.random.default_rng(seed)
    import cv2

    img = cv2.GaussianBlur(rng.integers(0, 256, (size, size, 3), dtype=np.uint8), (0, 0), 2.0)
    return AerialMap(image=img, resolution=0.3, top_left=(0.0, size * 0.3))


class _Pointwise(nn.Module):
    """A stride-8 backbone without padding: exactly translation-equivariant on multiples of 8 px."""

    stride = 8

    def __init__(self, c: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, c, 8, stride=8)

    def forward(self, x):
        return torch.tanh(self.proj(x))


@pytest.fixture(scope="module")
def model() -> BEVLocModel:
    torch.manual_seed(0)
    return BEVLocModel(ModelConfig.small()).eval()


def test_dense_equals_chips_for_an_equivariant_backbone():
    """With a padding-free backbone the dense head (box filter + dilated conv) is the chip head."""
    m = _map()
    torch.manual_seed(2)
    model = BEVLocModel(ModelConfig.small()).eval()
    model.fine.backbone = _Pointwise(model.cfg.fine.backbone.out_channels)
    step = 8 * LearnedMatcher(m, model).geometry.resolution  # one feature cell, m
    e_g = nn.functional.normalize(torch.randn(model.cfg.fine.embedding_dim), dim=0)
    centre = np.array([90.0, 90.0])
    vols = {}
    for mode in ("dense", "chips"):
        cfg = LearnedConfig(fine_mode=mode, fine_step_m=step, yaw_range_deg=10.0, yaw_step_deg=10.0, rotated_scope="full", chip_cache=0)
        vols[mode] = LearnedMatcher(m, model, cfg).fine_window(e_g, centre, 0.4, radius=2 * step)
    d, c = vols["dense"], vols["chips"]
    assert d.scores.shape == c.scores.shape == (3, 5, 5)
    np.testing.assert_allclose(d.points, c.points)
    np.testing.assert_allclose(d.scores, c.scores, atol=2e-5)
    # "peak" scope: the rotated yaws are scored only on the 3 x 3 points around the unrotated peak
    p = LearnedMatcher(m, model, LearnedConfig(fine_step_m=step, yaw_range_deg=10.0, yaw_step_deg=10.0, yaw_mode="test", chip_cache=0)).fine_window(
        e_g, centre, 0.4, radius=2 * step)
    np.testing.assert_allclose(p.scores[0], c.scores[0], atol=1e-6)
    iu, iv = np.unravel_index(np.argmax(c.scores[0]), (5, 5))
    near = np.zeros((5, 5), bool)
    near[max(iu - 1, 0) : iu + 2, max(iv - 1, 0) : iv + 2] = True
    np.testing.assert_allclose(p.scores[1:][:, near], c.scores[1:][:, near], atol=1e-6)
    assert np.all(np.isneginf(p.scores[1:][:, ~near]))


def test_chip_cache_reuses_world_anchored_chips(model):
    """With the cache the lattice is world-anchored (yaws on 2.5 deg bins, each yaw's centre on
    its frame's 1 m grid); the cached scores equal freshly encoded ones, a repeated window encodes
    nothing, and a window 1 m further along only encodes its new row."""
    m = _map()
    e_g = nn.functional.normalize(torch.randn(model.cfg.fine.embedding_dim), dim=0)
    cached = LearnedMatcher(m, model, LearnedConfig(yaw_range_deg=0.0))
    w = cached.fine_window(e_g, np.array([90.3, 89.6]), 0.41, 3.0)
    assert w.yaws[0] == pytest.approx(math.radians(22.5))  # 0.41 rad = 23.5 deg -> the 22.5 deg bin
    c, s = math.cos(w.yaws[0]), math.sin(w.yaws[0])
    uv = np.einsum("ij,uvj->uvi", np.array([[c, s], [-s, c]]), w.points[0])
    np.testing.assert_allclose(uv, np.round(uv), atol=1e-9)
    fresh = LearnedMatcher(m, model, LearnedConfig(yaw_range_deg=0.0, chip_cache=0))
    np.testing.assert_allclose(w.scores[0], fresh.fine.chip_scores(e_g, w.points[:1], w.yaws[:1])[0], atol=1e-5)
    assert cached.cache_stats() == {"hits": 0, "misses": 49}
    cached.fine_window(e_g, np.array([90.3, 89.6]), 0.41, 3.0)
    assert cached.cache_stats() == {"hits": 49, "misses": 49}
    cached.fine_window(e_g, np.array([90.3, 89.6]) + np.array([c, s]), 0.41, 3.0)  # 1 m forward
    assert cached.cache_stats() == {"hits": 49 + 42, "misses": 49 + 7}


def test_shipped_model_peaks_at_the_true_chip():
    """The shipped fine network, given the embedding of a chip, scores that chip's position best
    among the 1 m lattice around it (chips mode: the default)."""
    from bevloc.models import default_checkpoint

    net = BEVLocModel.from_checkpoint(str(default_checkpoint())).eval()
    m = _map(1)
    centre = np.array([90.0, 90.0])
    with torch.no_grad():
        e_g = net.fine(torch.from_numpy(LearnedMatcher(m, net).fine.chips(centre[None], np.array([0.3]), net.cfg.fine.chip_px)))[0]
    w = LearnedMatcher(m, net, LearnedConfig(yaw_range_deg=0.0)).fine_window(e_g, centre, 0.3, 5.0)
    assert np.unravel_index(np.argmax(w.scores[0]), w.scores[0].shape) == (5, 5)


def _window(center, peak_xy, peak=0.9, base=0.1, rot=0.2, yaws=(0.0, 0.35)) -> FineWindow:
    a = np.arange(-5, 6, 1.0)
    du, dv = np.meshgrid(a, a, indexing="ij")
    pts0 = np.stack([center[0] + du, center[1] + dv], axis=-1)
    pts = np.stack([pts0] * len(yaws))
    scores = np.full(pts.shape[:3], base)
    d = np.hypot(*(pts0 - np.asarray(peak_xy)).transpose(2, 0, 1))
    scores[0] = base + (peak - base) * np.exp(-0.5 * d**2)
    scores[1:] = rot
    return FineWindow(np.asarray(center, float), 1.0, np.asarray(yaws), pts, scores)


def _matcher_with(windows, model, **cfg):
    m = LearnedMatcher(_map(), model, LearnedConfig(temperature=0.05, covariance_floor_m=0.0, **cfg))
    m.windows = lambda *a, **k: (windows, "test")
    return m


class _Ground:
    """A learned window with a given embedding and coverage."""

    def embedding(self):
        return torch.zeros(1)

    def coverage(self) -> float:
        return 1.0


def test_register_reads_the_window_and_reports_the_scan(model):
    """``register(window, prior)``: the window's E_G and coverage around the prior (its covariance
    picks the search), the best window in the diagnostics with the two stage times; off the map,
    refused before any scan."""
    from bevloc.types import Estimate

    w = _window((100.0, 100.0), (102.0, 99.0))
    m = _matcher_with([w], model)
    reg = m.register(_Ground(), Estimate(1.0, 100.0, 100.0, 0.0, np.eye(3)))
    ref = m.register_embedding(1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), 0.0, np.eye(2))
    assert reg.accepted and (reg.x, reg.y, reg.yaw, reg.score) == (ref.x, ref.y, ref.yaw, ref.score)
    scan = reg.diagnostics.scan
    assert scan.frame == "body" and scan.volume is w.scores and scan.chip_geometry == m.geometry
    np.testing.assert_array_equal(scan.center, w.center)
    assert set(reg.diagnostics.seconds) == {"ground_window", "register"}
    off = m.register(_Ground(), Estimate(1.0, -50.0, 100.0, 0.0, np.eye(3)))
    assert off.reason == "estimate outside the map" and off.diagnostics.scan is None and not off.diagnostics.seconds


def test_registration_is_the_softmax_mean_and_covariance(model):
    w = _window((100.0, 100.0), (102.0, 99.0))
    reg = _matcher_with([w], model).register_embedding(1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), 0.0, np.eye(2))
    pts, sc = w.points[0].reshape(-1, 2), w.scores[0].ravel()
    p = np.exp((sc - sc.max()) / 0.05)
    p /= p.sum()
    mu = p @ pts
    cov = ((pts - mu) * p[:, None]).T @ (pts - mu)
    assert reg.accepted, reg.reason
    np.testing.assert_allclose([reg.x, reg.y], mu)
    np.testing.assert_allclose(reg.covariance, cov, atol=1e-12)
    assert abs(reg.x - 102.0) < 0.05 and abs(reg.y - 99.0) < 0.05


def test_along_track_floor_follows_the_window_heading(model):
    yaw = 0.6
    w = _window((100.0, 100.0), (102.0, 99.0), yaws=(yaw, yaw + 0.35))
    base = _matcher_with([w], model).register_embedding(1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), yaw, np.eye(2))
    reg = _matcher_with([w], model, along_track_floor_m=3.0).register_embedding(1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), yaw, np.eye(2))
    fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    extra = reg.covariance - base.covariance
    np.testing.assert_allclose(fwd @ extra @ fwd, 9.0, atol=1e-9)
    np.testing.assert_allclose(left @ extra @ left, 0.0, atol=1e-9)
    np.testing.assert_allclose([reg.x, reg.y], [base.x, base.y])


def test_ridge_axis_is_unobserved_and_the_other_kept(model):
    """ridge_ratio: a volume flat along x to the window's border (a trail) constrains y only; its x
    variance becomes ridge_sigma_m^2. Flat on both axes rejects; a peaked volume is unchanged."""
    w = _window((100.0, 100.0), (102.0, 99.0))
    du = w.points[0, :, :, 1] - 99.0
    w.scores[0] = 0.1 + 0.8 * np.exp(-0.5 * du**2)  # a ridge along x through y = 99
    reg = _matcher_with([w], model, ridge_ratio=0.5, ridge_sigma_m=40.0).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    plain = _matcher_with([w], model, max_sigma_m=10.0).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert reg.accepted, reg.reason
    assert reg.extras["unobserved_axes"] == 1
    np.testing.assert_allclose(reg.covariance[0, 0], 1600.0, rtol=1e-9)
    np.testing.assert_allclose(reg.covariance[1, 1], plain.covariance[1, 1], rtol=1e-9)
    assert abs(reg.y - 99.0) < 0.05 and abs(reg.covariance[0, 1]) < 1e-6
    flat = _window((100.0, 100.0), (102.0, 99.0))
    flat.scores[0] = 0.5
    reg = _matcher_with([flat], model, ridge_ratio=0.5).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert not reg.accepted and reg.reason.startswith("flat")
    peaked = _window((100.0, 100.0), (102.0, 99.0))
    a = _matcher_with([peaked], model, ridge_ratio=0.5).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    b = _matcher_with([peaked], model).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert a.extras["unobserved_axes"] == 0
    np.testing.assert_allclose(a.covariance, b.covariance, atol=1e-12)


def test_edge_peak_rejection_is_optional(model):
    w = _window((100.0, 100.0), (105.0, 100.0))  # the peak on the window's +x border
    assert _matcher_with([w], model).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2)).accepted
    reg = _matcher_with([w], model, reject_edge_peak=True).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert not reg.accepted and reg.reason.startswith("edge")
    inner = _window((100.0, 100.0), (103.0, 100.0))
    assert _matcher_with([inner], model, reject_edge_peak=True).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2)).accepted


def test_registration_rejects_rotated_and_ambiguous_matches(model):
    rotated = _window((100.0, 100.0), (102.0, 99.0), rot=0.95)
    reg = _matcher_with([rotated], model, min_yaw_contrast=0.0).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert not reg.accepted and reg.reason.startswith("rotated match")
    twin = _window((100.0, 100.0), (96.0, 100.0))
    twin.scores[0] = np.maximum(twin.scores[0], _window((100.0, 100.0), (104.0, 100.0)).scores[0])
    reg = _matcher_with([twin], model).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert not reg.accepted and reg.reason.startswith("ambiguous")
    reg = _matcher_with([twin], model).register_embedding(1.0, torch.zeros(1), 0.001, np.zeros(2) + 100, 0.0, np.eye(2))
    assert not reg.accepted and reg.reason.startswith("coverage")
    # the same two maxima joined by a ridge (a trail) are one mode: accepted, the ridge in the covariance
    ridge = twin.scores[0]
    ridge[1:10, 5] = np.maximum(ridge[1:10, 5], 0.88)
    reg = _matcher_with([twin], model, max_sigma_m=10.0).register_embedding(1.0, torch.zeros(1), 1.0, np.zeros(2) + 100, 0.0, np.eye(2))
    assert reg.accepted, reg.reason
    assert reg.covariance[0, 0] > 4 * reg.covariance[1, 1]


def test_yaw_estimate_is_the_softmax_over_the_scanned_yaws(model):
    """yaw_mode="estimate": the yaw is the softmax mean of the best score near the peak at each
    scanned yaw, its variance the softmax spread plus the floor; "test" keeps the prior's yaw."""
    w = _window((100.0, 100.0), (102.0, 99.0), rot=0.85, yaws=(0.1, 0.1 - 0.2, 0.1 + 0.2))
    w.scores[2] = 0.88  # the +0.2 rad chips nearly match
    reg = _matcher_with([w], model, yaw_mode="estimate", yaw_factor=True, yaw_sigma_floor_deg=2.0).register_embedding(
        1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), 0.1, np.eye(2))
    s = np.array([0.9, 0.85, 0.88])
    p = np.exp((s - s.max()) / 0.05)
    p /= p.sum()
    d = np.array([0.0, -0.2, 0.2])
    mean = p @ d
    assert reg.accepted, reg.reason
    assert reg.yaw == pytest.approx(0.1 + mean)
    assert reg.yaw_variance == pytest.approx(p @ (d - mean) ** 2 + math.radians(2.0) ** 2)
    plain = _matcher_with([w], model, yaw_mode="test").register_embedding(1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), 0.1, np.eye(2))
    assert plain.yaw == 0.1 and plain.yaw_variance is None
    # without yaw_factor the yaw is measured (and reported) but carries no variance: no yaw factor
    quiet = _matcher_with([w], model, yaw_mode="estimate", yaw_factor=False).register_embedding(1.0, torch.zeros(1), 1.0, np.array([100.0, 100.0]), 0.1, np.eye(2))
    assert quiet.yaw == pytest.approx(reg.yaw) and quiet.yaw_variance is None


def test_yaw_estimate_rescans_the_winning_rotation(model):
    """A fine network with the trained one's yaw response (a plateau within 8 deg of the true
    heading, steep beyond) and a position peak: with the prior heading 15 deg off, "estimate"
    measures the heading from the rotated chips near the peak, scans the whole volume at the
    scanned yaw nearest it (index 0 of the window) and reports the heading to within a step;
    "test" keeps the prior's volume and rejects the registration as a rotated match."""
    true_xy, true_yaw = np.array([101.0, 99.0]), 0.3

    def scores(e_g, pts, yaws):
        dyaw = np.abs(np.rad2deg(np.asarray(yaws) - true_yaw))[:, None, None]
        d = np.hypot(*(pts - true_xy).transpose(3, 0, 1, 2))
        return 0.9 * np.exp(-0.5 * (d / 2.0) ** 2) - 0.05 * np.clip(dyaw - 8.0, 0.0, None)

    prior_yaw = true_yaw - math.radians(15.0)
    out = {}
    for mode in ("estimate", "test"):
        m = LearnedMatcher(_map(), model, LearnedConfig(yaw_mode=mode, yaw_factor=True, yaw_step_deg=5.0, temperature=0.03, chip_cache=0))
        m.fine.chip_scores = scores
        w = m.fine_window(torch.zeros(1), np.array([100.0, 100.0]), prior_yaw, 4.0)
        out[mode] = (w, m.assess(1.0, [w], "tracking", 1.0, np.array([100.0, 100.0]), prior_yaw))
    w, reg = out["estimate"]
    assert abs(math.degrees(w.yaws[0] - true_yaw)) <= 5.0 and np.all(np.isfinite(w.scores[0]))
    assert reg.accepted, reg.reason
    assert abs(math.degrees(reg.yaw - true_yaw)) < 5.0
    assert reg.yaw_variance >= math.radians(5.0) ** 2
    np.testing.assert_allclose([reg.x, reg.y], true_xy, atol=0.5)
    w, reg = out["test"]
    assert w.yaws[0] == pytest.approx(prior_yaw) and not reg.accepted and reg.reason.startswith("rotated match")
    assert reg.yaw == prior_yaw and reg.yaw_variance is None


def test_coarse_windows_follow_the_paper_weights(model):
    m = LearnedMatcher(_map(size=900), model, LearnedConfig(coarse="always", top_k=5, yaw_range_deg=0.0, fine_step_m=4.0))
    e_g = nn.functional.normalize(torch.randn(model.cfg.fine.embedding_dim), dim=0)
    wins, how = m.windows(e_g, np.array([135.0, 135.0]), 0.0, None)
    assert how == "coarse" and len(wins) == 5
    np.testing.assert_allclose([w.weight for w in wins], [0.7 / 3] * 3 + [0.15, 0.15])
    centers, scores = m.coarse(e_g, np.array([135.0, 135.0]))
    np.testing.assert_allclose(wins[0].center, centers[np.argmax(scores)])
    # a confident prior scans one window around the estimate instead
    assert m.windows(e_g, np.array([135.0, 135.0]), 0.0, 1.0)[1] == "coarse"  # coarse="always"
    m = LearnedMatcher(m.map, model, LearnedConfig(yaw_range_deg=0.0, fine_step_m=4.0))
    wins, how = m.windows(e_g, np.array([135.0, 135.0]), 0.0, 1.0)
    assert how == "tracking" and len(wins) == 1 and np.allclose(wins[0].center, [135.0, 135.0])


needs_renderer = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")


@needs_renderer
def test_localize_learned_mode_end_to_end(tiny_world, tmp_path, model):
    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    ckpt = tmp_path / "m.pt"
    model_fresh = BEVLocModel(ModelConfig.small())
    model_fresh.calibration = {"temperature": 0.03}
    model_fresh.save(str(ckpt))
    out = tmp_path / "out"
    conf = tmp_path / "loc.yaml"
    conf.write_text("learned:\n  top_k: 2\n")
    rc = main(["localize", str(bag), "--map", str(world / "map.tif"), "--out", str(out), "--checkpoint", str(ckpt),
               "--gt", str(bag)[:-4] + ".gt.tum", "--gps", "first", "--volumes", "1", "--config", str(conf)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "learned" and summary["frames"] == 25
    assert summary["fusion"]["registrations"] >= 1
    assert "register" in summary["timings_ms"] and "ground_frame" in summary["timings_ms"]
    assert math.isfinite(summary["metrics_vs_ground_truth"]["bevloc"]["ape_rmse"])


@needs_renderer
def test_localize_rejects_a_bad_checkpoint(tiny_world, tmp_path, capsys):
    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    rc = main(["localize", str(bag), "--map", str(world / "map.tif"), "--out", str(tmp_path / "o"), "--checkpoint", str(bad)])
    assert rc != 0
    assert "bad.pt" in capsys.readouterr().err


def test_checkpoint_keeps_the_calibration(tmp_path, model):
    model.calibration = {"temperature": 0.042}
    model.save(str(tmp_path / "c.pt"))
    assert BEVLocModel.from_checkpoint(str(tmp_path / "c.pt")).calibration == {"temperature": 0.042}
    with pytest.raises(CheckpointError):
        BEVLocModel.from_checkpoint(str(Path(tmp_path) / "missing.pt"))


def test_localizer_config_file(tmp_path):
    from bevloc.errors import ConfigError
    from bevloc.localize.localizer import load_localizer_config

    f = tmp_path / "c.yaml"
    f.write_text("learned:\n  top_k: 5\n  coarse: always\nfusion:\n  registration_rate_hz: 2.0\n")
    cfg = load_localizer_config(f)
    assert cfg.learned.top_k == 5 and cfg.learned.coarse == "always" and cfg.fusion.registration_rate_hz == 2.0
    assert cfg.classical.grid.shape == (107, 107, 5)
    f.write_text("learned:\n  topk: 5\n")
    with pytest.raises(ConfigError, match="topk"):
        load_localizer_config(f)


def test_motion_confirmation_defaults_by_mode(model):
    from dataclasses import replace

    from bevloc.fusion import FusionConfig
    from bevloc.localize.localizer import LEARNED_CONFIRM_TRAVEL_M, Localizer, LocalizerConfig

    m = _map()
    assert Localizer(LocalizerConfig(), m, model).graph.config.confirm_travel_m == LEARNED_CONFIRM_TRAVEL_M
    assert Localizer(LocalizerConfig(), m, None).graph.config.confirm_travel_m == 0.0
    explicit = replace(LocalizerConfig(), fusion=FusionConfig(confirm_travel_m=7.0))
    assert Localizer(explicit, m, None).graph.config.confirm_travel_m == 7.0
