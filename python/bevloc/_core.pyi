"""Native kernels of bevloc (Rust, built by maturin). Low-level: most users call the typed
wrappers in ``bevloc.geometry``, ``bevloc.maps`` and ``bevloc.matching``.

Conventions (``rust/src/lib.rs``): SI units; map frame ENU; body FLU; camera optical frame
(x right, y down, z forward); ``T_target_source`` maps source coordinates into target; pixel
centres at integer (u, v); BEV arrays are ``(C, X, Y)`` with X along +x (forward) and Y along +y
(left) of the grid frame.

Array policy: dtypes are never converted — a wrong dtype raises ``bevloc.errors.DtypeError``;
a wrong rank or extent raises ``ShapeError``; non-finite/singular/non-rigid inputs raise
``InvalidValueError``; empty inputs where data is required raise ``EmptyInputError``. Arrays of
any memory layout (non-contiguous, negative strides) are accepted. Every kernel releases the GIL
and runs on the bevloc thread pool (see ``set_num_threads``), which is safe to use in forked
``torch.utils.data.DataLoader`` workers.
"""

import numpy as np
import numpy.typing as npt

__version__: str

Voxel3 = tuple[float, float, float]
Shape3 = tuple[int, int, int]

def set_num_threads(n: int) -> None:
    """Use ``n >= 1`` threads for the kernels in this process (overrides ``BEVLOC_NUM_THREADS``)."""

def get_num_threads() -> int:
    """Threads the next kernel call will use: ``set_num_threads`` value, else ``BEVLOC_NUM_THREADS``,
    else the core count (1 in a forked child such as a DataLoader worker)."""

# --- geometry -------------------------------------------------------------------------------

# --- tiling ---------------------------------------------------------------------------------
# Chip layout (BEV layout of lib.rs): chip[i, j] samples the map at the body-frame point
# (x, y) = ((i + 0.5 - S/2) * scale, (j + 0.5 - S/2) * scale) map pixels, x forward, y left, of a
# frame at pixel (u, v) = center with heading yaw (rad, CCW from east = +u): u = cu + east,
# v = cv - north for the world offset R(yaw) [x, y]. At yaw 0, i runs east (+u), j north (-v).
# Bilinear; a sample is valid iff 0 <= u <= W - 1 and 0 <= v <= H - 1; invalid samples are 0.
# Images are (H, W, C) uint8 or float32, any C; output is float32 (uint8 keeps its 0-255 scale).

def extract_chips(
    image: npt.NDArray[np.uint8] | npt.NDArray[np.float32],
    centers: npt.NDArray[np.float64],
    yaws: npt.NDArray[np.float64],
    size: int,
    scale: float = 1.0,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Rotated chips of a map, computed sample by sample (only the chips' pixels).

    image: (H, W, C) uint8 or float32. centers: (B, 2) float64 chip centres (u, v) in pixels
    (pixel centres at integers). yaws: (B,) float64 headings in radians, CCW from east.
    size: S >= 1 chip pixels. scale: map pixels per chip pixel (> 0).
    Returns chips (B, S, S, C) float32 and valid (B, S, S) bool (layout above). Raises
    DtypeError / ShapeError for bad arrays, InvalidValueError for non-finite centres or yaws,
    size < 1 or scale <= 0.
    """

def extract_cells(
    image: npt.NDArray[np.uint8] | npt.NDArray[np.float32],
    center: tuple[float, float],
    crop_size: int,
    cell_size: int,
    stride: int | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Map-aligned (yaw 0, scale 1) cells tiling the crop_size x crop_size crop centred at
    center = (u, v) pixels.

    Per axis n = (crop_size - cell_size) // stride + 1 cells (stride defaults to cell_size:
    non-intersecting cells, n = crop_size // cell_size), spaced stride pixels and centred on
    center. Cell (a, b), a east and b north, has its centre at (u + (a - (n-1)/2) stride,
    v - (b - (n-1)/2) stride) and flat index a * n + b. Returns cells (n*n, cell_size,
    cell_size, C) float32 (chip layout at yaw 0), centers (n*n, 2) float64 pixels (u, v) and
    valid (n*n, cell_size, cell_size) bool. crop_size < cell_size or a size < 1 raise
    InvalidValueError.
    """

def rotate_crop(
    image: npt.NDArray[np.uint8] | npt.NDArray[np.float32],
    center: tuple[float, float],
    yaw: float,
    size: int,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """One chip: the size x size crop at center (u, v) pixels rotated into heading yaw (rad,
    CCW from east), scale 1. Returns (size, size, C) float32 and (size, size) bool."""

# --- render ---------------------------------------------------------------------------------
# The synthetic world's ray-casting renderer (rust/src/render). World frame: local ENU metres,
# origin at the world's south-west corner (x east, y north, z up). Rasters are north-up: sample
# [r, c] sits at x = (c + 0.5) * res, y = (rows - r - 0.5) * res; bilinear between samples,
# clamped to the edge sample outside them.

class Scene:
    """An immutable scene (thread-safe; every method releases the GIL and runs on the pool).

    Args:
        height: float32 (Hh, Wh), terrain height in metres, north-up, ``height_res`` m/sample.
        height_res: metres per height sample (> 0).
        albedo: uint8 (Ha, Wa, 3), ground RGB, north-up, ``albedo_res`` m/sample.
        albedo_res: metres per albedo sample (> 0).
        objects: float32 (N, 12) rows ``[kind, x, y, z_base, a, b, h, r, g, b_col, p0, p1]``
            (N may be 0). kind 0 = tree: trunk cylinder of radius p0 (0 <= p0 <= a) up to the
            canopy base at z_base + h, canopy ellipsoid with horizontal semi-axis a and vertical
            semi-axis b centred at z_base + h + b, colour (r, g, b_col) in [0, 1] (trunk: the
            colour darkened x0.45, mixed half-way to a grey-brown bark), p1 in [0, 1] canopy lumpiness.
            kind 1 = bush/rock: ellipsoid (a, a, b) centred at z_base + b * p0 (p0 = 0.6 rocks,
            shaded as stone when p0 < 0.7; 0.8 bushes, shaded as foliage), p1 texture amplitude.
            kind 2 = building: box with half-extents a (x) and b (y), height h > 0 from z_base,
            yawed by p0 (rad, counter-clockwise from east); roof colour (r, g, b_col), walls x0.7.
            a, b > 0 and h >= 0 for every kind.
        sky: 3 floats in [0, 1], the sky colour at the horizon (distant surfaces fade to it).
        sun_dir: 3 floats, unit vector pointing TO the sun in world ENU. Default: elevation
            ~55 deg from the south-east.
        ambient: ambient light factor in [0, 2].
        shadow: float32 (Hs, Ws) in [0, 1] or None: direct-sun multiplier on the ground
            (precomputed canopy/building cast shadows), north-up. None = lit everywhere.
        shadow_res: metres per shadow sample; None = the shadow raster spans the albedo
            raster's extent (albedo_res * Wa / Ws).
        haze: haze extinction in 1/m (the horizon sky colour mixes in as 1 - exp(-haze * d)).

    Raises:
        ShapeError, DtypeError: wrong array shapes/dtypes (the message names the argument).
        InvalidValueError: resolution <= 0, NaN heights, a bad object row (the message gives the
            row and column), shadow outside [0, 1], a non-unit ``sun_dir``.
        EmptyInputError: an empty height/albedo/shadow raster.
    """

    def __init__(
        self,
        height: npt.NDArray[np.float32],
        height_res: float,
        albedo: npt.NDArray[np.uint8],
        albedo_res: float,
        objects: npt.NDArray[np.float32],
        sky: npt.ArrayLike | None = None,
        sun_dir: npt.ArrayLike | None = None,
        ambient: float = 0.35,
        shadow: npt.NDArray[np.float32] | None = None,
        shadow_res: float | None = None,
        haze: float = 0.006,
    ) -> None: ...
    @property
    def num_objects(self) -> int:
        """Number of objects."""
    @property
    def extent(self) -> tuple[float, float]:
        """World extent of the height raster ``(width east, height north)`` in metres."""
    def render_camera(
        self,
        T_world_cam: npt.NDArray[np.float64],
        K: npt.NDArray[np.float64],
        width: int,
        height: int,
        max_range: float = 80.0,
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]:
        """Render a pinhole RGB-D frame.

        Args:
            T_world_cam: float64 (4, 4), rigid, camera optical frame (x right, y down,
                z forward) -> world.
            K: float64 (3, 3) intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixel
                centres at integer (u, v).
            width, height: image size in pixels (>= 1).
            max_range: the distance along each ray (m) that is searched; surfaces fade into the
                sky colour towards it.

        Returns:
            rgb: uint8 (height, width, 3).
            depth: float32 (height, width), z in the optical frame (m); +inf for sky / nothing
                within ``max_range``.
        """
    def render_ortho(self, x_min: float, y_max: float, width: int, height: int, resolution: float) -> npt.NDArray[np.uint8]:
        """Orthographic top-down view, north-up: uint8 (height, width, 3) with pixel (r, c)
        centred at x = x_min + (c + 0.5) * resolution, y = y_max - (r + 0.5) * resolution
        (metres). Shows the highest surface (canopy / roof / rock / ground), Lambert-shaded
        with the scene's sun; the ground also by ``shadow``. resolution <= 0 -> InvalidValueError."""
    def height_at(self, xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
        """Terrain height (m) at float64 (N, 2) world points ``(x, y)``: float32 (N,), bilinear."""
