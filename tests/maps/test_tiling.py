"""Rust tiling kernels (``bevloc._core.extract_chips`` / ``extract_cells`` / ``rotate_crop``) and
their world-coordinate wrappers in ``bevloc.maps.tiling``, checked against the OpenCV reference."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bevloc
from bevloc import _core, errors
from bevloc.maps import AerialMap, extract_cells, extract_chips, rotate_crop
from reference.tiling import (
    chip_positions,
    cv2_quantizes_positions,
    extract_cells_cv2,
    extract_chips_cv2,
    rotate_crop_cv2,
)

QUANTIZED = cv2_quantizes_positions()


def tolerance(image: np.ndarray) -> float:
    """How far OpenCV's bilinear warp may be from the exact one on this image.

    uint8: OpenCV rounds the output to an integer (0.5) and uses 15-bit fixed-point weights
    (< 255 * 4 / 2**15 = 0.03). float32: rounding of a few products (1e-5 relative). Builds that
    round sample positions to 1/32 px (|du|, |dv| <= 1/64) add up to (1/64) * (Gu + Gv) <= G/32,
    G the largest difference between neighbouring pixels.
    """
    img = image.astype(np.float64)
    scale = float(np.abs(img).max()) if img.size else 1.0
    tol = 0.5 + 255 * 4 / 2**15 if image.dtype == np.uint8 else 1e-5 * max(scale, 1.0)
    if QUANTIZED:
        g = max(np.abs(np.diff(img, axis=0)).max(initial=0), np.abs(np.diff(img, axis=1)).max(initial=0))
        tol += g / 32
    return tol


def near_border(image: np.ndarray, centers: np.ndarray, yaws: np.ndarray, size: int, scale: float) -> np.ndarray:
    """(B, S, S): samples within 1e-9 px of the valid rectangle's edge (float rounding may put
    them on either side in two implementations)."""
    h, w = image.shape[:2]
    out = []
    for c, y in zip(centers, yaws):
        u, v = chip_positions((c[0], c[1]), float(y), size, scale)
        d = np.minimum.reduce([np.abs(u), np.abs(u - (w - 1)), np.abs(v), np.abs(v - (h - 1))])
        out.append(d < 1e-9)
    return np.array(out).reshape(len(centers), size, size)


def assert_matches_cv2(image, centers, yaws, size, scale=1.0):
    chips, valid = _core.extract_chips(image, centers, yaws, size, scale)
    ref, ref_valid = extract_chips_cv2(image, centers, yaws, size, scale)
    assert chips.shape == ref.shape and chips.dtype == np.float32
    assert valid.shape == ref_valid.shape and valid.dtype == np.bool_
    edge = near_border(image, centers, yaws, size, scale)
    assert np.array_equal(valid | edge, ref_valid | edge)
    both = valid & ref_valid
    err = np.abs(chips - ref)[both]
    assert err.size == 0 or err.max() <= tolerance(image), err.max()
    assert not chips[~valid].any(), "invalid samples must be 0"
    return chips, valid


def random_image(rng, h, w, c, dtype):
    if dtype == np.uint8:
        return rng.integers(0, 256, (h, w, c), dtype=np.uint8)
    return rng.normal(0.0, 10.0, (h, w, c)).astype(np.float32)


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
@pytest.mark.parametrize("channels", [1, 3, 4, 6])
@pytest.mark.parametrize("scale", [1.0, 0.7, 2.5])
def test_chips_match_opencv(dtype, channels, scale):
    rng = np.random.default_rng(channels * 10 + int(scale * 10))
    image = random_image(rng, 70, 90, channels, dtype)
    # Centres on, near and off the map (off-map chips are partly or wholly invalid).
    centers = np.column_stack([rng.uniform(-25, 115, 40), rng.uniform(-25, 95, 40)])
    yaws = rng.uniform(-2 * np.pi, 2 * np.pi, 40)
    for size in (1, 8, 17):
        chips, valid = assert_matches_cv2(image, centers, yaws, size, scale)
    assert valid.any() and not valid.all()  # the draw covers on- and off-map samples


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_full_circle_of_yaws_matches_opencv(dtype):
    rng = np.random.default_rng(7)
    image = random_image(rng, 64, 64, 3, dtype)
    yaws = np.linspace(-np.pi, np.pi, 73)  # every 5 degrees, both ends
    centers = np.tile([[31.7, 30.2]], (len(yaws), 1))
    chips, valid = assert_matches_cv2(image, centers, yaws, 24)
    assert valid.all()


def test_integer_positions_reproduce_pixels_exactly():
    rng = np.random.default_rng(3)
    image = random_image(rng, 20, 30, 3, np.uint8)
    # Odd size at an integer centre, yaw 0: chip[i, j] = image[cv - (j - 4), cu + (i - 4)].
    chips, valid = _core.extract_chips(image, np.array([[10.0, 9.0]]), np.array([0.0]), 9)
    assert valid.all()
    i, j = np.meshgrid(np.arange(9), np.arange(9), indexing="ij")
    np.testing.assert_array_equal(chips[0], image[9 - (j - 4), 10 + (i - 4)].astype(np.float32))


@pytest.mark.parametrize("crop,cell,stride", [(378, 32, None), (100, 16, None), (101, 16, 7), (64, 32, 16), (40, 40, None)])
def test_cells_match_opencv(crop, cell, stride):
    rng = np.random.default_rng(crop + cell)
    image = random_image(rng, 420, 400, 3, np.uint8)
    center = (190.3, 230.6)
    cells, centers, valid = _core.extract_cells(image, center, crop, cell, stride)
    ref, ref_centers, ref_valid = extract_cells_cv2(image, center, crop, cell, stride)
    n = (crop - cell) // (stride or cell) + 1
    assert cells.shape == (n * n, cell, cell, 3) and centers.shape == (n * n, 2)
    np.testing.assert_allclose(centers, ref_centers, atol=1e-9)
    assert np.array_equal(valid, ref_valid)
    assert np.abs(cells - ref)[valid].max() <= tolerance(image)
    # The block of cells is centred on the requested centre.
    np.testing.assert_allclose(centers.mean(axis=0), center, atol=1e-9)


def test_cells_running_off_the_map_are_padded():
    image = np.full((50, 50, 1), 7, np.uint8)
    cells, centers, valid = _core.extract_cells(image, (2.0, 47.0), 40, 10)
    assert 0 < valid.mean() < 1
    assert np.all(cells[valid] == 7) and not cells[~valid].any()


def test_rotate_crop_matches_opencv():
    rng = np.random.default_rng(11)
    image = random_image(rng, 80, 80, 4, np.float32)
    chip, valid = _core.rotate_crop(image, (40.2, 39.1), 0.9, 50)
    ref, ref_valid = rotate_crop_cv2(image, (40.2, 39.1), 0.9, 50)
    assert chip.shape == (50, 50, 4) and valid.shape == (50, 50)
    assert np.array_equal(valid, ref_valid)
    assert np.abs(chip - ref)[valid].max() <= tolerance(image)


def test_any_memory_layout_is_accepted():
    rng = np.random.default_rng(5)
    base = random_image(rng, 40, 60, 4, np.uint8)
    view = base[::-1, ::2, 1:]  # negative and non-unit strides
    centers, yaws = np.array([[10.5, 12.25], [3.0, 30.0]]), np.array([0.3, 2.0])
    a = _core.extract_chips(view, centers, yaws, 12)
    b = _core.extract_chips(np.ascontiguousarray(view), centers, yaws, 12)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = _core.extract_chips(np.asfortranarray(view), np.asfortranarray(centers), yaws[::1], 12)
    np.testing.assert_array_equal(a[0], c[0])


def test_thread_count_does_not_change_results():
    rng = np.random.default_rng(2)
    image = random_image(rng, 100, 100, 3, np.float32)
    centers, yaws = rng.uniform(0, 100, (64, 2)), rng.uniform(-3, 3, 64)
    before = bevloc.get_num_threads()
    try:
        bevloc.set_num_threads(1)
        one = _core.extract_chips(image, centers, yaws, 16)
        bevloc.set_num_threads(2)
        two = _core.extract_chips(image, centers, yaws, 16)
    finally:
        bevloc.set_num_threads(before)
    np.testing.assert_array_equal(one[0], two[0])
    np.testing.assert_array_equal(one[1], two[1])


def _chip_sum_in_child(queue) -> None:
    image = np.ones((32, 32, 3), np.uint8)
    chips, _ = _core.extract_chips(image, np.array([[16.0, 16.0]] * 8), np.zeros(8), 8)
    queue.put(float(chips.sum()))


def test_kernel_works_in_a_forked_child():
    _core.extract_chips(np.ones((8, 8, 1), np.uint8), np.zeros((4, 2)), np.zeros(4), 4)  # warm the pool
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_chip_sum_in_child, args=(queue,))
    proc.start()
    proc.join(timeout=30)
    assert proc.exitcode == 0
    assert queue.get(timeout=5) == 8 * 8 * 8 * 3


@settings(max_examples=60, deadline=None)
@given(
    cu=st.floats(-20, 60),
    cv=st.floats(-20, 50),
    yaw=st.floats(-7, 7),
    size=st.integers(1, 12),
    scale=st.floats(0.1, 4.0),
)
def test_bilinear_reproduces_a_linear_ramp(cu, cv, yaw, size, scale):
    """Property: on f(u, v) = a u + b v + c bilinear interpolation is exact, and validity is
    exactly the definition 0 <= u <= W - 1, 0 <= v <= H - 1."""
    h, w = 30, 40
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    image = (0.5 * uu - 0.25 * vv + 3.0).astype(np.float32)[:, :, None]
    chips, valid = _core.extract_chips(image, np.array([[cu, cv]]), np.array([yaw]), size, scale)
    u, v = chip_positions((cu, cv), yaw, size, scale)
    inside = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    edge = near_border(image, np.array([[cu, cv]]), np.array([yaw]), size, scale)[0]
    assert np.array_equal(valid[0] | edge, inside | edge)
    want = 0.5 * u - 0.25 * v + 3.0
    np.testing.assert_allclose(chips[0, :, :, 0][valid[0]], want[valid[0]], atol=1e-4)
    assert not chips[0][~valid[0]].any()


# --- bad input -------------------------------------------------------------------------------
def test_bad_arrays_raise_typed_errors():
    img = np.zeros((10, 10, 3), np.uint8)
    c, y = np.zeros((2, 2)), np.zeros(2)
    with pytest.raises(errors.DtypeError, match=r"image: expected dtype uint8 or float32.*float64"):
        _core.extract_chips(img.astype(np.float64), c, y, 4)
    with pytest.raises(errors.DtypeError, match="image"):
        _core.extract_chips([[1, 2]], c, y, 4)
    with pytest.raises(errors.ShapeError, match=r"image: expected shape \(H, W, C\), got \(10, 10\)"):
        _core.extract_chips(img[:, :, 0], c, y, 4)
    with pytest.raises(errors.ShapeError, match=r"centers: expected shape \(B, 2\), got \(2, 3\)"):
        _core.extract_chips(img, np.zeros((2, 3)), y, 4)
    with pytest.raises(errors.DtypeError, match="centers"):
        _core.extract_chips(img, c.astype(np.float32), y, 4)
    with pytest.raises(errors.ShapeError, match=r"yaws: expected shape \(B,\) with B = 2"):
        _core.extract_chips(img, c, np.zeros(3), 4)
    with pytest.raises(errors.EmptyInputError, match="image"):
        _core.extract_chips(np.zeros((0, 10, 3), np.uint8), c, y, 4)


def test_bad_values_raise_typed_errors():
    img = np.zeros((10, 10, 3), np.float32)
    c, y = np.zeros((2, 2)), np.zeros(2)
    with pytest.raises(errors.InvalidValueError, match="size: must be >= 1 pixel, got 0"):
        _core.extract_chips(img, c, y, 0)
    with pytest.raises(errors.InvalidValueError, match="size: must be >= 1 pixel, got -3"):
        _core.extract_chips(img, c, y, -3)
    with pytest.raises(errors.InvalidValueError, match="scale"):
        _core.extract_chips(img, c, y, 4, -1.0)
    with pytest.raises(errors.InvalidValueError, match="centers: row 1 is not finite"):
        _core.extract_chips(img, np.array([[0.0, 0.0], [np.nan, 1.0]]), y, 4)
    with pytest.raises(errors.InvalidValueError, match="yaws: element 0 is not finite"):
        _core.extract_chips(img, c, np.array([np.inf, 0.0]), 4)
    with pytest.raises(errors.InvalidValueError, match="crop_size: must be >= cell_size"):
        _core.extract_cells(img, (5.0, 5.0), 16, 32)
    with pytest.raises(errors.InvalidValueError, match="stride"):
        _core.extract_cells(img, (5.0, 5.0), 64, 32, 0)
    with pytest.raises(errors.InvalidValueError, match="center"):
        _core.extract_cells(img, (np.nan, 5.0), 64, 32)
    chips, valid = _core.extract_chips(img, np.zeros((0, 2)), np.zeros(0), 4)
    assert chips.shape == (0, 4, 4, 3) and valid.shape == (0, 4, 4)


# --- world-coordinate wrappers (bevloc.maps.tiling) ------------------------------------------
def blob_map(res=0.5) -> AerialMap:
    """A 101 x 101 map, robot cell in the middle (pixel 50, 50), a bright 3 x 3 blob 10 m east
    and 5 m north of it."""
    img = np.zeros((101, 101, 3), np.uint8)
    u, v = 50 + int(10 / res), 50 - int(5 / res)
    img[v - 1 : v + 2, u - 1 : u + 2] = 255
    return AerialMap(img, res, (1000.0, 2000.0), "EPSG:32617")


@pytest.mark.parametrize(
    "yaw_deg,forward,left",
    [(0, 10, 5), (90, 5, -10), (180, -10, -5), (-90, -5, 10), (45, 7.5 * np.sqrt(2), -2.5 * np.sqrt(2))],
)
def test_blob_appears_where_the_body_frame_says(yaw_deg, forward, left):
    """chip[i, j]: i forward, j left. A blob 10 m east / 5 m north of the robot is (forward, left)
    = (10, 5) m facing east, (5, -10) facing north, and so on."""
    m = blob_map()
    robot = m.pixel_to_world([50.0, 50.0])[0]
    s = 61  # odd: sample (30, 30) is the robot
    chips = extract_chips(m, robot, [np.deg2rad(yaw_deg)], s)
    img = chips.images[0, :, :, 0]
    i, j = np.unravel_index(np.argmax(img), img.shape)
    cy, cx = np.average(np.indices(img.shape), axis=(1, 2), weights=img)
    assert abs(cy - (30 + forward / m.resolution)) < 0.5 and abs(cx - (30 + left / m.resolution)) < 0.5, (i, j)


def test_orientation_picture(tmp_path):
    """Render the map and chips at four headings (a picture for a human check, in tmp_path) and
    assert the blob's quadrant in each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = blob_map()
    robot = m.pixel_to_world([50.0, 50.0])[0]
    yaws = np.deg2rad([0, 90, 180, 270])
    chips = extract_chips(m, np.tile(robot, (4, 1)), yaws, 61)
    fig, axes = plt.subplots(1, 5, figsize=(15, 3))
    axes[0].imshow(m.image)
    axes[0].set_title("map (north up)")
    for ax, chip, yaw in zip(axes[1:], chips.images, yaws):
        # Show the chip as a BEV: forward (i) up, left (j) to the left.
        ax.imshow(chip[::-1, ::-1].astype(np.uint8))
        ax.set_title(f"yaw {np.rad2deg(yaw):.0f} deg (forward up)")
    fig.savefig(tmp_path / "orientation.png")
    plt.close(fig)
    # (is the blob ahead?, is it to the left?) for each heading.
    sides = []
    for chip in chips.images[..., 0]:
        i, j = np.average(np.indices(chip.shape), axis=(1, 2), weights=chip)
        sides.append((bool(i > 30), bool(j > 30)))
    assert sides == [(True, True), (True, False), (False, False), (False, True)]


def test_wrapper_matches_kernel_in_pixels():
    m = synthetic_map = AerialMap(np.random.default_rng(0).integers(0, 256, (80, 90, 3), dtype=np.uint8), 0.3, (5e5, 4e6), 32617)
    xy = m.pixel_to_world([[20.25, 30.5], [60.0, 10.0]])
    chips = extract_chips(m, xy, [0.2, -1.0], 16, chip_resolution=0.6)
    ref = _core.extract_chips(m.image, m.world_to_pixel(xy), np.array([0.2, -1.0]), 16, 2.0)
    np.testing.assert_array_equal(chips.images, ref[0])
    np.testing.assert_array_equal(chips.valid, ref[1])
    crop = rotate_crop(synthetic_map, xy[0], 0.2, 16)
    np.testing.assert_array_equal(crop.images, _core.rotate_crop(m.image, tuple(m.world_to_pixel(xy)[0]), 0.2, 16)[0])


def test_cells_in_world_metres():
    m = AerialMap(np.zeros((400, 400, 3), np.uint8), 0.3, (5e5, 4e6), 32617)
    robot = m.pixel_to_world([200.0, 200.0])[0]
    cells = extract_cells(m, robot, 378, 32)
    assert cells.per_axis == 11 and cells.images.shape == (121, 32, 32, 3)
    np.testing.assert_allclose(cells.centers[60], robot, atol=1e-9)
    # a (first index) steps east, b north, 32 px = 9.6 m apart.
    np.testing.assert_allclose(cells.centers[61] - cells.centers[60], [0.0, 9.6], atol=1e-9)
    np.testing.assert_allclose(cells.centers[71] - cells.centers[60], [9.6, 0.0], atol=1e-9)
    assert cells.valid.all()


def test_robot_off_the_map_is_an_error_and_partial_crops_are_padded():
    m = blob_map()
    x_min, y_min, x_max, y_max = m.bounds
    with pytest.raises(errors.OutOfBoundsError, match=r"xy\[1\] = \(1060\.000, 2000\.000\) m lies outside the map: x in \[1000\.00, 1050\.50\]"):
        extract_chips(m, [[1001.0, 1999.0], [1060.0, 2000.0]], [0.0, 0.0], 8)
    with pytest.raises(errors.OutOfBoundsError, match="EPSG:32617"):
        extract_cells(m, [990.0, 1990.0], 40, 8)
    with pytest.raises(errors.OutOfBoundsError):
        rotate_crop(m, [1020.0, 2010.0], 0.0, 8)
    corner = extract_chips(m, [x_min + 1.0, y_max - 1.0], [0.0], 40)  # north-west corner
    assert 0.05 < corner.valid.mean() < 0.5
    assert not corner.images[~corner.valid].any()
    with pytest.raises(errors.ShapeError, match=r"yaws: expected shape \(2,\)"):
        extract_chips(m, [[1001.0, 1999.0], [1002.0, 1999.0]], [0.0], 8)
    with pytest.raises(errors.InvalidValueError, match="chip_resolution"):
        extract_chips(m, [1001.0, 1999.0], [0.0], 8, chip_resolution=0.0)


def test_nodata_pixels_are_invalid_in_chips_and_cells():
    img = np.full((60, 60, 3), 100, np.uint8)
    img[:, 30:] = 0  # the east half has no data
    m = AerialMap(img, 1.0, (0.0, 60.0), 32617, nodata=0)
    chips = extract_chips(m, m.pixel_to_world([30.0, 30.0]), [0.0], 20)
    # yaw 0: i runs east; u = 30 + (i - 9.5) reaches the nodata column 30 from i = 9 (u = 29.5).
    assert chips.valid[0, :9].all() and not chips.valid[0, 9:].any()
    assert np.all(chips.images[0][chips.valid[0]] == 100) and not chips.images[0][~chips.valid[0]].any()
    cells = extract_cells(m, m.pixel_to_world([30.0, 30.0]), 40, 10)
    # Cell centres at u = 15, 25, 35, 45; the u = 25 cell's last column (u = 29.5) touches u = 30.
    u = m.world_to_pixel(cells.centers)[:, 0]
    assert cells.valid[u == 15].all() and not cells.valid[u >= 35].any()
    assert cells.valid[u == 25][:, :9].all() and not cells.valid[u == 25][:, 9:].any()
