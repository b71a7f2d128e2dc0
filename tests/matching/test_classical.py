"""Classical RGB registration: a BEV cut from the map at a known pose is found there."""

import math

import cv2
import numpy as np
import pytest

from bevloc.errors import ConfigError
from bevloc.grid import GridSpec
from bevloc.maps import AerialMap
from bevloc.maps.tiling import extract_chips
from bevloc.matching.classical import ClassicalConfig, ClassicalMatcher

GRID = GridSpec(voxel_size=(0.3, 0.3, 3.0), shape=(64, 64, 3))


def textured_map(seed: int = 0, size: int = 700) -> AerialMap:
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3), np.float32)
    for scale, amp in ((64, 1.0), (16, 0.6), (4, 0.3)):
        n = rng.random((size // scale + 2, size // scale + 2, 3)).astype(np.float32)
        img += amp * cv2.resize(n, (size, size), interpolation=cv2.INTER_CUBIC)[:size, :size]
    img = (255 * (img - img.min()) / (img.max() - img.min())).astype(np.uint8)
    return AerialMap(image=img, resolution=0.3, top_left=(500000.0, 4480000.0 + size * 0.3), crs=32617)


def bev_at(m: AerialMap, xy, yaw, rng):
    """What a perfect ground BEV would hold: the map in the robot frame, some cells missing."""
    chip = extract_chips(m, np.array([xy]), [yaw], GRID.shape[0], chip_resolution=0.3).images[0]
    colour = chip.transpose(2, 0, 1) / 255.0
    colour = 0.8 * colour + 0.1 + rng.normal(0, 0.03, colour.shape)  # another "day": gain, offset, noise
    weight = (rng.random(GRID.shape[:2]) > 0.3).astype(np.float32)
    weight[:, : GRID.shape[1] // 3] = 0  # nothing behind-left of the robot
    return colour.astype(np.float32), weight


@pytest.mark.parametrize("true_yaw_deg", [0.0, 37.0, 100.0, -135.0])
def test_finds_the_true_pose_from_an_offset_prior(true_yaw_deg):
    rng = np.random.default_rng(1)
    m = textured_map()
    x0, y0 = m.pixel_to_world(np.array([[350.0, 350.0]]))[0]
    truth = np.array([x0 + 4.0, y0 - 2.5])
    colour, weight = bev_at(m, truth, math.radians(true_yaw_deg), rng)
    matcher = ClassicalMatcher(m, ClassicalConfig(grid=GRID, search_radius_m=10.0))
    prior = truth + np.array([-6.0, 5.0])
    reg = matcher.scan(1.0, colour, weight, prior, math.radians(true_yaw_deg + 8.0))
    assert reg.accepted, reg.reason
    assert np.hypot(reg.x - truth[0], reg.y - truth[1]) < 0.6
    assert abs(math.degrees(reg.yaw) - true_yaw_deg) < 3.0
    assert np.all(np.linalg.eigvalsh(reg.covariance) > 0)


def test_covariance_scale_widens_the_covariance_only():
    rng = np.random.default_rng(2)
    m = textured_map()
    x0, y0 = m.pixel_to_world(np.array([[350.0, 350.0]]))[0]
    truth = np.array([x0 + 1.0, y0 + 2.0])
    colour, weight = bev_at(m, truth, 0.3, rng)
    regs = {}
    for scale in (1.0, 4.0):
        matcher = ClassicalMatcher(m, ClassicalConfig(grid=GRID, search_radius_m=6.0, covariance_scale=scale))
        regs[scale] = matcher.scan(1.0, colour, weight, truth + 1.5, 0.3)
    a, b = regs[1.0], regs[4.0]
    assert a.accepted and b.accepted
    assert (a.x, a.y, a.yaw, a.extras["sigma_max"]) == (b.x, b.y, b.yaw, b.extras["sigma_max"])  # same estimate, same tests
    floor = np.eye(2) * ClassicalConfig().covariance_floor_m ** 2
    np.testing.assert_allclose(b.covariance - floor, 4.0 * (a.covariance - floor), rtol=1e-9, atol=1e-12)
    with pytest.raises(ConfigError, match="covariance_scale"):
        ClassicalConfig(covariance_scale=0.0)


def test_little_data_is_rejected_with_a_reason():
    m = textured_map()
    xy = m.pixel_to_world(np.array([[350.0, 350.0]]))[0]
    matcher = ClassicalMatcher(m, ClassicalConfig(grid=GRID))
    reg = matcher.scan(0.0, np.zeros((3, 64, 64), np.float32), np.zeros((64, 64), np.float32), xy, 0.0)
    assert not reg.accepted and "coverage" in reg.reason


def test_featureless_map_is_ambiguous():
    m = AerialMap(image=np.full((400, 400, 3), 120, np.uint8), resolution=0.3, top_left=(0.0, 120.0))
    xy = m.pixel_to_world(np.array([[200.0, 200.0]]))[0]
    rng = np.random.default_rng(0)
    colour = rng.random((3, 64, 64)).astype(np.float32)
    reg = ClassicalMatcher(m, ClassicalConfig(grid=GRID, search_radius_m=8.0)).scan(0.0, colour, np.ones((64, 64), np.float32), xy, 0.0)
    assert not reg.accepted


def test_search_window_follows_the_prior_uncertainty():
    m = textured_map()
    cfg = ClassicalConfig(grid=GRID)
    matcher = ClassicalMatcher(m, cfg)
    assert matcher.search_window(None, None) == (cfg.search_radius_m, cfg.yaw_range_deg)
    r, a = matcher.search_window(np.diag([1.0, 0.25]), math.radians(1.0) ** 2)
    assert r == pytest.approx(3.0 * 1.0 + cfg.search_margin_m)
    assert a == pytest.approx(max(cfg.min_yaw_range_deg, 3.0 + cfg.yaw_margin_deg))
    assert matcher.search_window(np.eye(2) * 0.01, 0.0) == (cfg.min_search_radius_m, cfg.min_yaw_range_deg)
    assert matcher.search_window(np.eye(2) * 400.0, 1.0) == (cfg.search_radius_m, cfg.yaw_range_deg)


def test_narrow_window_still_finds_a_close_prior():
    rng = np.random.default_rng(2)
    m = textured_map()
    truth = m.pixel_to_world(np.array([[340.0, 360.0]]))[0]
    colour, weight = bev_at(m, truth, 0.4, rng)
    reg = ClassicalMatcher(m, ClassicalConfig(grid=GRID)).scan(0.0, colour, weight, truth + [1.5, -1.0], 0.4 + math.radians(3), 4.0, 6.0)
    assert reg.accepted, reg.reason
    assert np.hypot(reg.x - truth[0], reg.y - truth[1]) < 0.6
    assert reg.extras["search_radius_m"] == 4.0


class _Rendered:
    """A window whose BEV is given (what ``ClassicalMatcher.register`` reads of a ``LocalBev``)."""

    def __init__(self, colour, weight) -> None:
        self.bev = (colour, weight)

    def render(self):
        return self.bev


def test_register_scans_the_prior_search_window_and_reports_the_scan():
    """``register(window, prior)`` renders the window and scans the prior's ``search_window``
    (the same registration as ``scan`` over it), with the volume and the matched BEV in the
    diagnostics; an estimate off the map is refused before any scan."""
    from bevloc.types import Estimate

    rng = np.random.default_rng(3)
    m = textured_map()
    truth = m.pixel_to_world(np.array([[340.0, 360.0]]))[0]
    colour, weight = bev_at(m, truth, 0.4, rng)
    matcher = ClassicalMatcher(m, ClassicalConfig(grid=GRID))
    cov = np.diag([1.0, 1.0, math.radians(1.0) ** 2])
    prior = Estimate(2.0, truth[0] + 1.0, truth[1] - 1.0, 0.4 + math.radians(2), cov)
    reg = matcher.register(_Rendered(colour, weight), prior)
    r, a = matcher.search_window(cov[:2, :2], cov[2, 2])
    ref = matcher.scan(2.0, colour, weight, np.array([prior.x, prior.y]), prior.yaw, r, a)
    assert reg.accepted, reg.reason
    assert (reg.stamp, reg.x, reg.y, reg.yaw, reg.extras["search_radius_m"]) == (ref.stamp, ref.x, ref.y, ref.yaw, r)
    scan = reg.diagnostics.scan
    assert scan.frame == "map" and scan.bev[0] is colour and scan.volume.shape[0] == len(scan.yaws)
    np.testing.assert_array_equal(scan.volume, ref.diagnostics.scan.volume)
    assert set(reg.diagnostics.seconds) == {"bev_render", "register"} and min(reg.diagnostics.seconds.values()) >= 0
    off = Estimate(2.0, m.bounds[0] - 50.0, truth[1], 0.0, cov)
    out = matcher.register(_Rendered(colour, weight), off)
    assert not out.accepted and out.reason == "estimate outside the map" and out.diagnostics.scan is None
    assert matcher.cache_stats() == {"hits": 0, "misses": 0}
