"""bevloc.matching.volume / _core scan kernels against the numpy references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from bevloc import errors
from bevloc.matching import (
    DenseScanConfig,
    chip_scores,
    dense_scan,
    fuse_volumes,
    offset_centres,
    paper_weights,
    volume_stats,
    volume_stats_from_prob,
)
from reference import scan as ref

F = np.float32
YAWS_90 = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2, np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, np.pi / 4, -np.pi / 4,
                    3 * np.pi / 4 + 0.01, 2.9, -3.1, 0.3])


def random_case(rng, c=3, h=7, w=7, hh=16, ww=18, holes=0.2):
    t = rng.standard_normal((c, h, w)).astype(F)
    tm = ((rng.random((h, w)) > holes) * rng.random((h, w))).astype(F)
    x = rng.standard_normal((c, hh, ww)).astype(F)
    xm = (rng.random((hh, ww)) > holes).astype(F)
    return t, tm, x, xm


def assert_volume_close(a, b, tol):
    fin = np.isfinite(b)
    np.testing.assert_array_equal(np.isfinite(a), fin)
    assert np.all(a[~fin] == -np.inf)
    np.testing.assert_allclose(a[fin], b[fin], atol=tol)


@pytest.mark.parametrize("normalize", ["ncc", "dot"])
@pytest.mark.parametrize("method", ["fft", "direct", "auto"])
def test_dense_matches_reference_with_holes_and_invalid_region(normalize, method):
    rng = np.random.default_rng(0)
    t, tm, x, xm = random_case(rng)
    xm[:, :6] = 0.0  # an all-invalid strip -> -inf offsets
    t[0, tm == 0] = np.nan  # ignored under a zero mask
    cfg = DenseScanConfig(normalize=normalize, min_overlap=0.6, canvas=9, method=method)
    got = dense_scan(t, tm, x, xm, YAWS_90, cfg)
    want = ref.dense_scan(t, tm, x, xm, YAWS_90, normalize=normalize, min_overlap=0.6, canvas=9)
    assert got.shape == (len(YAWS_90), 16 - 9 + 1, 18 - 9 + 1) and got.dtype == np.float32
    assert np.isinf(got).any() and np.isfinite(got).any()
    assert_volume_close(got, want, 2e-4)


@pytest.mark.parametrize("normalize", ["ncc", "dot"])
def test_dense_fft_on_a_target_valid_everywhere_matches_reference(normalize):
    # an all-ones target mask takes the FFT path's constant template-side sums
    rng = np.random.default_rng(3)
    t, tm, x, _ = random_case(rng, holes=0.3)
    xm = np.ones(x.shape[1:], np.float32)
    cfg = DenseScanConfig(normalize=normalize, min_overlap=0.5, canvas=9, method="fft")
    got = dense_scan(t, tm, x, xm, YAWS_90, cfg)
    want = ref.dense_scan(t, tm, x, xm, YAWS_90, normalize=normalize, min_overlap=0.5, canvas=9)
    assert np.isfinite(got).all()
    assert_volume_close(got, want, 2e-4)


def test_dense_non_square_template_and_strided_inputs():
    rng = np.random.default_rng(1)
    t, tm, x, xm = random_case(rng, c=2, h=5, w=9, hh=14, ww=13)
    tt = np.ascontiguousarray(t[:, ::-1])[:, ::-1]  # negative strides
    xx = np.asfortranarray(x)
    got = dense_scan(tt, tm, xx, xm, YAWS_90[:5], DenseScanConfig(canvas=11))
    want = ref.dense_scan(t, tm, x, xm, YAWS_90[:5], canvas=11)
    assert_volume_close(got, want, 2e-4)


@settings(max_examples=20, deadline=None)
@given(c=st.integers(1, 4), h=st.integers(2, 6), extra=st.integers(0, 5), seed=st.integers(0, 2**31),
       yaw=st.floats(-7.0, 7.0), normalize=st.sampled_from(["ncc", "dot"]))
def test_dense_fft_direct_reference_agree(c, h, extra, seed, yaw, normalize):
    rng = np.random.default_rng(seed)
    t, tm, x, xm = random_case(rng, c=c, h=h, w=h, hh=h + extra + 2, ww=h + extra, holes=0.3)
    tm[0, 0] = 1.0
    yaws = np.array([yaw, yaw + np.pi / 2])
    cfg = DenseScanConfig(normalize=normalize, min_overlap=0.3)
    f = dense_scan(t, tm, x, xm, yaws, DenseScanConfig(normalize=normalize, min_overlap=0.3, method="fft"))
    d = dense_scan(t, tm, x, xm, yaws, DenseScanConfig(normalize=normalize, min_overlap=0.3, method="direct"))
    want = ref.dense_scan(t, tm, x, xm, yaws, normalize=normalize, min_overlap=cfg.min_overlap)
    assert_volume_close(d, want, 1e-4)
    assert_volume_close(f, want, 1e-3)


def smooth_field(rng, hh, ww):
    waves = rng.uniform([-0.4, -0.4, 0.0], [0.4, 0.4, 6.0], size=(14, 3))
    ii, jj = np.meshgrid(np.arange(hh), np.arange(ww), indexing="ij")
    return sum(np.sin(a * ii + b * jj + p) for a, b, p in waves)


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, 100.0, -135.0, 180.0, 37.0])
def test_finds_a_rotated_cut_out(yaw_deg):
    """A template seen from target index p at yaw: template[c + d] = target[p + R(yaw) d]."""
    rng = np.random.default_rng(5)
    hh, ww, s = 60, 54, 17
    field = smooth_field(rng, hh, ww)
    yaw = np.deg2rad(yaw_deg)
    p = np.array([33.0, 24.0])
    ctr = (s - 1) / 2
    di, dj = np.meshgrid(np.arange(s) - ctr, np.arange(s) - ctr, indexing="ij")
    coords = np.stack([p[0] + np.cos(yaw) * di - np.sin(yaw) * dj, p[1] + np.sin(yaw) * di + np.cos(yaw) * dj])
    tmpl = ndimage.map_coordinates(field, coords, order=3)[None].astype(F)
    yaws = np.deg2rad(np.arange(-180.0, 180.0, 1.0))
    vol = dense_scan(tmpl, np.ones((s, s), F), field[None].astype(F), np.ones((hh, ww), F), yaws)
    r, u, v = np.unravel_index(np.argmax(vol), vol.shape)
    ci, cj = offset_centres((hh, ww), (s, s))
    assert (ci[u], cj[v]) == (33.0, 24.0)
    assert abs(np.rad2deg(ref.wrap(yaws[r] - yaw))) <= 1.0
    assert vol[r, u, v] > 0.97


def test_forward_axis_pointing_north_matches_at_plus_90():
    s, hh = 9, 21
    tmpl = np.zeros((1, s, s), F)
    tmpl[0, 4:, 4] = 1.0  # a bar from the centre along +x (forward)
    target = np.zeros((1, hh, hh), F)
    target[0, 10, 10:15] = 1.0  # a bar from (10, 10) along axis 1 (north)
    yaws = np.deg2rad([0.0, 90.0, 180.0, -90.0])
    vol = dense_scan(tmpl, np.ones((s, s), F), target, np.ones((hh, hh), F), yaws)
    r, u, v = np.unravel_index(np.argmax(vol), vol.shape)
    assert (r, u + 4, v + 4) == (1, 10, 10)
    assert vol[1, 6, 6] == pytest.approx(1.0, abs=1e-5)


def test_chip_scores_match_reference():
    rng = np.random.default_rng(2)
    g = rng.standard_normal(32).astype(F)
    chips = rng.standard_normal((3, 5, 4, 32)).astype(F)
    got = chip_scores(g, chips)
    assert got.shape == (3, 5, 4) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref.chip_scores(g, chips), rtol=1e-5, atol=1e-5)
    with pytest.raises(errors.ShapeError, match="chips"):
        chip_scores(g, chips[..., :31])
    with pytest.raises(errors.DtypeError, match="ground"):
        chip_scores(g.astype(np.float64), chips)
    bad = chips.copy()
    bad[1, 2, 3, 0] = np.nan
    with pytest.raises(errors.InvalidValueError, match=r"\(1, 2, 3\)"):
        chip_scores(g, bad)


def test_volume_stats_match_reference():
    rng = np.random.default_rng(3)
    scores = rng.standard_normal((5, 9, 11)).astype(F)
    scores[2, :4] = -np.inf
    xs = 500000.0 + np.arange(9.0)
    ys = 4400000.0 - 3.0 + np.arange(11.0)
    yaws = np.deg2rad(np.linspace(-20, 20, 5))
    got = volume_stats(scores, xs, ys, yaws, temperature=0.3, top_k=4, nms_radius=2)
    want = ref.volume_stats(scores, xs, ys, yaws, 0.3, 4, 2)
    for key, val in want.items():
        np.testing.assert_allclose(getattr(got, key), val, rtol=1e-9, atol=1e-9, err_msg=key)
    assert got.prob[2, :4].max() == 0.0
    assert got.prob.sum() == pytest.approx(1.0)


def test_covariance_of_a_known_gaussian_volume():
    xs = 300.0 + 0.5 * np.arange(81)
    ys = -50.0 + 0.5 * np.arange(91)
    mu, cov = np.array([320.0, -27.0]), np.array([[6.0, -2.0], [-2.0, 3.0]])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = np.stack([gx - mu[0], gy - mu[1]], -1)
    logp = -0.5 * np.einsum("ija,ab,ijb->ij", d, np.linalg.inv(cov), d)
    yaws = np.array([-0.1, 0.0, 0.1])
    scores = np.stack([logp - 2.0, logp, logp - 2.0]).astype(F)
    st_ = volume_stats(scores, xs, ys, yaws, temperature=1.0, top_k=1)
    np.testing.assert_allclose(st_.mean, mu, atol=1e-3)
    np.testing.assert_allclose(st_.cov, cov, atol=1e-2)
    assert st_.yaw_mean == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(st_.yaw_marginal, np.exp([-2, 0, -2]) / np.exp([-2, 0, -2]).sum(), rtol=1e-6)
    np.testing.assert_array_equal(st_.peak_index, [[1, 40, 46]])


def test_fusion_and_weights():
    rng = np.random.default_rng(4)
    vols = [rng.random((2, 3, 4)) for _ in range(4)]
    vols = [v / v.sum() for v in vols]
    w = paper_weights(4)
    np.testing.assert_allclose(w, [0.7 / 3] * 3 + [0.3])
    fused = fuse_volumes(vols, w)
    np.testing.assert_allclose(fused, sum(wk * v for wk, v in zip(w, vols)))
    assert fused.sum() == pytest.approx(1.0)
    st_ = volume_stats_from_prob(fused, np.arange(3.0), np.arange(4.0), np.array([0.0, 0.1]))
    np.testing.assert_allclose(st_.prob, fused, rtol=1e-6)
    with pytest.raises(errors.ShapeError, match=r"volumes\[1\]"):
        fuse_volumes([vols[0], vols[1][:, :2]], [1.0, 1.0])
    with pytest.raises(errors.InvalidValueError, match="weights"):
        fuse_volumes(vols[:2], [0.0, 0.0])
    with pytest.raises(errors.EmptyInputError):
        fuse_volumes([], [])


def test_bad_inputs_raise_specific_errors():
    rng = np.random.default_rng(6)
    t, tm, x, xm = random_case(rng)
    yaws = np.array([0.0])
    with pytest.raises(errors.DtypeError, match="template"):
        dense_scan(t.astype(np.float64), tm, x, xm, yaws)
    with pytest.raises(errors.ShapeError, match=r"template_mask: expected shape \(7, 7\)"):
        dense_scan(t, tm[:6], x, xm, yaws)
    with pytest.raises(errors.ShapeError, match="target"):
        dense_scan(t, tm, x[:2], xm, yaws)
    with pytest.raises(errors.EmptyInputError, match="yaws"):
        dense_scan(t, tm, x, xm, np.zeros(0))
    with pytest.raises(errors.InvalidValueError, match="normalize.*'ncc', 'dot'"):
        dense_scan(t, tm, x, xm, yaws, DenseScanConfig(normalize="cos"))  # type: ignore[arg-type]
    with pytest.raises(errors.InvalidValueError, match="canvas"):
        dense_scan(t, tm, x, xm, yaws, DenseScanConfig(canvas=8))
    bad = x.copy()
    bad[1, 3, 4] = np.inf
    xm2 = xm.copy()
    xm2[3, 4] = 1.0
    with pytest.raises(errors.InvalidValueError, match=r"target: non-finite value inf at \(1, 3, 4\)"):
        dense_scan(t, tm, bad, xm2, yaws)
    with pytest.raises(errors.InvalidValueError, match="target_mask"):
        dense_scan(t, tm, x, xm * 2.0, yaws)
    with pytest.raises(errors.InvalidValueError, match="yaws"):
        dense_scan(t, tm, x, xm, np.array([np.nan]))
    with pytest.raises(errors.InvalidValueError, match="scores.*-inf"):
        volume_stats(np.full((1, 2, 2), -np.inf, F), np.arange(2.0), np.arange(2.0), np.zeros(1), 1.0)
    with pytest.raises(errors.InvalidValueError, match="scores"):
        volume_stats(np.full((1, 2, 2), np.nan, F), np.arange(2.0), np.arange(2.0), np.zeros(1), 1.0)
    with pytest.raises(errors.ShapeError, match="xs"):
        volume_stats(np.zeros((1, 2, 2), F), np.arange(3.0), np.arange(2.0), np.zeros(1), 1.0)
    with pytest.raises(errors.InvalidValueError, match="temperature"):
        volume_stats(np.zeros((1, 2, 2), F), np.arange(2.0), np.arange(2.0), np.zeros(1), -1.0)


@pytest.mark.parametrize("method", ["fft", "direct"])
def test_flat_template_scores_zero_not_nan(method):
    rng = np.random.default_rng(7)
    _, tm, x, xm = random_case(rng)
    flat = np.full((3, 7, 7), 2.5, F)
    vol = dense_scan(flat, tm, x, xm, np.array([0.0, 0.4]), DenseScanConfig(method=method))
    assert not np.isnan(vol).any()
    assert np.all(vol[np.isfinite(vol)] == 0.0)


def test_offset_centres_and_default_canvas():
    ci, cj = offset_centres((3, 20, 17), (3, 6, 6))
    np.testing.assert_array_equal(ci, np.arange(15) + 2.5)
    assert cj.shape == (12,)
    ci, _ = offset_centres((20, 17), (5, 9), canvas=11)
    assert ci[0] == 5.0 and ci.shape == (10,)
    with pytest.raises(errors.ShapeError, match="target_shape"):
        offset_centres((5, 20), (7, 7))


def test_one_angle_convention_at_the_seam():
    """(-pi, pi] everywhere (rust/src/lib.rs): Python, the reference and the Rust yaw mean agree at +-pi."""
    from bevloc.types import wrap_angle

    seam = np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi, np.nextafter(-np.pi, -np.inf), np.nextafter(np.pi, np.inf)])
    for w in (wrap_angle(seam), ref.wrap(seam)):
        assert np.all((w > -np.pi) & (w <= np.pi)), w
    assert wrap_angle(-np.pi) == np.pi and ref.wrap(-np.pi) == np.pi
    np.testing.assert_array_equal(ref.wrap(seam), wrap_angle(seam))
    # a volume whose only yaw is -pi: its circular mean is reported as +pi by the kernel
    st_ = volume_stats(np.zeros((1, 2, 2), F), np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([-np.pi]), 1.0, 1)
    assert st_.yaw_mean == np.pi
