"""bevloc.trajectory: the one TUM reader and writer, and the localizer's GPS projection rules."""

import math

import numpy as np
import pytest

from bevloc.errors import ConfigError, InvalidValueError, ShapeError
from bevloc.io.frame import GpsFix
from bevloc.localize.stream import gps_in_world
from bevloc.trajectory import odom_in_world, read_tum, registration_integrity, tum_line, write_tum


def test_planar_and_full_lines_keep_their_formats():
    # the localizer's planar line: z, qx, qy as the literal 0.0 (trajectory.tum's bytes)
    assert tum_line([12.5, 1.0, -2.0, math.pi / 2]) == "12.500000000 1.0000 -2.0000 0.0 0.0 0.0 0.707106781 0.707106781\n"
    assert tum_line([0.0, 1.0, 2.0, 0.0], position_digits=9).split()[1] == "1.000000000"
    # synth's ground-truth line: every number with its decimals
    full = tum_line([1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1.0], stamp_digits=6, quaternion_digits=8)
    assert full == "1.000000 2.0000 3.0000 4.0000 0.00000000 0.00000000 0.00000000 1.00000000\n"
    with pytest.raises(ShapeError, match="4 .* or 8"):
        tum_line([1.0, 2.0, 3.0])


def test_write_then_read_round_trips(tmp_path):
    rows = np.array([[1.0, 10.0, 20.0, 0.3], [1.1, 10.5, 20.5, -3.0]])
    path = write_tum(tmp_path / "t.tum", rows, "stamp x y z qx qy qz qw (test)")
    assert path.read_text().startswith("# stamp x y z qx qy qz qw (test)\n")
    np.testing.assert_allclose(read_tum(path), rows, atol=1e-8)
    (tmp_path / "bad.tum").write_text("1 2 3 4\n")
    with pytest.raises(ConfigError, match="expected 8 columns"):
        read_tum(tmp_path / "bad.tum")


def test_odometry_is_anchored_at_the_first_estimate():
    odom = np.array([[5.0, 5.0, 0.0], [6.0, 5.0, 0.0]])
    w = odom_in_world(odom, np.array([100.0, 200.0, math.pi / 2]), odom[0])
    np.testing.assert_allclose(w, [[100.0, 200.0, math.pi / 2], [100.0, 201.0, math.pi / 2]], atol=1e-12)


class _Map:
    def __init__(self, crs):
        self.crs = crs

    def latlon_to_world(self, lat, lon):
        if abs(lat) > 90:
            raise InvalidValueError("lat, lon: expected finite degrees with |lat| <= 90")
        if lat == 1.0:
            raise RuntimeError("something unexpected")
        return np.array([[lon * 10.0, lat * 10.0]])


def _fix(lat, status=0):
    return GpsFix(0.0, lat, 2.0, 0.0, np.zeros((3, 3)), status)


def test_gps_projection_skips_only_what_is_expected():
    m = _Map("EPSG:32617")
    np.testing.assert_allclose(gps_in_world(m, _fix(3.0)), [20.0, 30.0])
    assert gps_in_world(m, None) is None
    assert gps_in_world(m, _fix(3.0, status=-1)) is None  # no fix
    assert gps_in_world(m, _fix(95.0)) is None  # an invalid fix is skipped
    assert gps_in_world(_Map(None), _fix(3.0)) is None  # a local map frame has no lat/lon
    with pytest.raises(RuntimeError):  # anything else is reported, not swallowed
        gps_in_world(m, _fix(1.0))


def test_registration_integrity_counts_errors_beyond_three_sigma():
    gt_t = np.array([0.0, 10.0])
    gt_xy = np.array([[0.0, 0.0], [10.0, 0.0]])  # 1 m/s east
    t = np.array([1.0, 2.0, 5.0, 9.0, 20.0])
    xy = np.array([[1.0, 0.5], [2.0, 0.0], [5.0, 4.0], [9.0, -2.9], [0.0, 0.0]])
    cov = np.array([np.eye(2)] * 4 + [np.eye(2)])
    r = registration_integrity(t, xy, cov, gt_t, gt_xy)
    # errors 0.5, 0, 4 (beyond 3 sigma), 2.9 (inside); the last one lies outside the truth's span
    assert r["registrations"] == 4 and r["beyond"] == 1 and r["beyond_share"] == pytest.approx(0.25)
    assert r["median_error_m"] == pytest.approx((0.5 + 2.9) / 2)
    assert r["mean_mahalanobis2"] == pytest.approx((0.25 + 0 + 16 + 2.9**2) / 4)
    # a wider covariance along y takes the 4 m error inside 3 sigma
    wide = cov.copy()
    wide[2] = np.diag([1.0, 4.0])
    assert registration_integrity(t, xy, wide, gt_t, gt_xy)["beyond"] == 0
    empty = registration_integrity(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, 2)), gt_t, gt_xy)
    assert empty["registrations"] == 0 and math.isnan(empty["beyond_share"])
    with pytest.raises(ShapeError):
        registration_integrity(t, xy[:2], cov, gt_t, gt_xy)
