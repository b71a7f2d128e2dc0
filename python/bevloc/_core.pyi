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

from typing import Self, TypeAlias, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "__version__",
    "set_num_threads",
    "get_num_threads",
    "unproject",
    "voxelize",
    "pool_bev",
    "voxel_segments",
    "lift_bev",
    "warp_bev",
    "relative_poses",
    "temporal_stack",
    "extract_chips",
    "extract_cells",
    "rotate_crop",
    "dense_scan",
    "chip_scores",
    "volume_stats",
    "Scene",
]

__version__: str

# stub-only aliases (private: not in the extension)
_Voxel3: TypeAlias = tuple[float, float, float]
_Shape3: TypeAlias = tuple[int, int, int]

def set_num_threads(n: int) -> None:
    """Use ``n >= 1`` threads for the kernels in this process (overrides ``BEVLOC_NUM_THREADS``)."""

def get_num_threads() -> int:
    """Threads the next kernel call will use: ``set_num_threads`` value, else ``BEVLOC_NUM_THREADS``,
    else the core count (1 in a forked child such as a DataLoader worker)."""

# --- geometry -------------------------------------------------------------------------------
# Grid arguments are ``GridSpec.core_args()``: ``voxel_size = (vx, vy, vz)`` m, ``shape =
# (nx, ny, nz)`` voxel counts, ``origin = (x0, y0, z0)`` m (min corner of voxel (0, 0, 0)) in the
# grid frame = robot body frame ``base`` (FLU). Flat voxel index ``(i * ny + j) * nz + k`` with
# ``i = floor((x - x0) / vx)`` etc.; ``-1`` = invalid or outside. Float results are computed in
# float64 from the float32 inputs and rounded once to float32; per-voxel sums accumulate in float64.

def unproject(
    depth: npt.NDArray[np.float32],
    K: npt.NDArray[np.float64],
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = float("inf"),
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Depth image -> 3-D points in the camera optical frame (x right, y down, z forward).

    ``depth``: (H, W) float32, metres along the optical axis (a 16UC1 millimetre image is converted
    by the caller: ``depth_mm.astype(np.float32) / 1000``; 0 is then invalid). ``K``: (3, 3)
    float64 ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` in pixels, pixel centres at integers.
    Feature cell ``(u', v')`` of a stride-``s`` map uses pixel ``(s*u' + s//2, s*v' + s//2)``:
    ray ``y_n = (v - cy) / fy``, ``x_n = (u - cx) / fx - skew * y_n / fx``; point
    ``(x_n z, y_n z, z)`` computed in float64 and rounded to float32.
    Returns ``points`` (H//s, W//s, 3) float32 (NaN where invalid) and ``valid`` (H//s, W//s) bool:
    finite, ``> 0`` and ``min_depth <= z <= max_depth``.
    Raises ``DtypeError``/``ShapeError`` for bad arrays, ``EmptyInputError`` for H or W = 0,
    ``InvalidValueError`` for non-finite K, fx or fy <= 0, a bad last row, stride outside
    [1, min(H, W)] or min_depth > max_depth (or NaN).
    """

def voxelize(
    points: npt.NDArray[np.float32],
    T_grid_cam: npt.NDArray[np.float64],
    voxel_size: _Voxel3,
    shape: _Shape3,
    origin: _Voxel3,
    valid: npt.NDArray[np.bool_] | None = None,
) -> npt.NDArray[np.int64]:
    """Camera-frame points (N, 3) float32 -> flat voxel index (N,) int64 of ``T_grid_cam @ p``.

    ``T_grid_cam``: (4, 4) float64 rigid (finite, last row [0, 0, 0, 1], max|R^T R - I| < 1e-4,
    det R > 0; ``InvalidValueError`` naming T_grid_cam otherwise). Non-finite points,
    ``valid == False`` (``valid``: (N,) bool) and points outside the grid give -1: invalid depth
    never lands in the robot's voxel. N = 0 gives an empty array. Bad grid values (voxel sizes
    <= 0, counts < 1, non-finite origin) raise ``InvalidValueError``.
    """

def pool_bev(
    features: npt.NDArray[np.float32], voxel_idx: npt.NDArray[np.int64], shape: _Shape3
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Per-voxel mean of point features, then max over each z pillar -> BEV.

    ``features``: (N, C) float32, C >= 1 (``EmptyInputError`` otherwise); ``voxel_idx``: (N,)
    int64, -1 = ignored, any other value outside [0, nx*ny*nz) -> ``OutOfBoundsError``.
    Returns ``bev`` (C, nx, ny) float32 (grid frame: axis 1 along +x forward, axis 2 along +y left)
    and ``occupancy`` (nx, ny) bool. The mean is count-aware; the pillar max runs over occupied
    voxels only (so it can be negative) and propagates NaN like numpy; an empty pillar is 0 and
    False. N = 0 gives zeros.
    """

def voxel_segments(
    voxel_idx: npt.NDArray[np.int64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Sorted segments of the entries ``>= 0`` of ``voxel_idx`` (N,) int64 (negatives dropped).

    Returns ``order`` (M,) (indices of those entries, stably sorted by voxel id), ``starts``
    (S + 1,) and ``voxels`` (S,) ascending: ``order[starts[s]:starts[s+1]]`` all lie in voxel
    ``voxels[s]``. What the differentiable torch path (cumsum trick) needs.
    """

def lift_bev(
    features: npt.NDArray[np.float32],
    depth: npt.NDArray[np.float32],
    K: npt.NDArray[np.float64],
    T_grid_cam: npt.NDArray[np.float64],
    voxel_size: _Voxel3,
    shape: _Shape3,
    origin: _Voxel3,
    stride: int = 1,
    min_depth: float = 0.0,
    max_depth: float = float("inf"),
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Fused ``unproject -> voxelize -> pool_bev`` (bit-identical to composing them).

    ``features``: (C, H//stride, W//stride) float32 feature map, cell (v', u') = features[:, v', u'];
    ``depth``: (H, W) float32 metres; ``K``, ``T_grid_cam`` and the grid as in ``unproject`` /
    ``voxelize``. Returns ``bev`` (C, nx, ny) float32 and ``occupancy`` (nx, ny) bool.
    """

def warp_bev(
    bev: npt.NDArray[np.float32],
    T_src_dst: npt.NDArray[np.float64],
    voxel_xy: tuple[float, float],
    origin_xy: tuple[float, float],
) -> npt.NDArray[np.float32]:
    """Warp a BEV (C, X, Y) float32 by the SE(2) pose ``T_src_dst`` = [x, y, yaw] (3,) float64
    (m, m, rad: the destination frame's pose in the source frame).

    ``out[c, i, j]`` = bilinear sample of ``bev[c]`` at ``T_src_dst * p_dst(i, j)``, with
    ``p_dst(i, j) = (x0 + (i + 0.5) vx, y0 + (j + 0.5) vy)`` and continuous index
    ``fi = (p.x - x0)/vx - 0.5``; neighbours outside the array contribute 0 (= torch
    ``grid_sample(padding_mode="zeros", align_corners=False)``). An exactly zero pose copies.
    Empty extents raise ``EmptyInputError``; a non-finite pose or cell size <= 0 ``InvalidValueError``.
    """

def relative_poses(poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``poses`` (B, 3) float64, ``poses[k] = T_odom_base_k`` as [x, y, yaw] -> (B, 3)
    ``T_k_ref = inv(T_odom_k) * T_odom_ref`` with ref = the LAST pose (last row [0, 0, 0]); yaw
    wrapped to (-pi, pi]. B = 0 raises ``EmptyInputError``, non-finite values ``InvalidValueError``.
    """

def temporal_stack(
    bevs: npt.NDArray[np.float32],
    poses: npt.NDArray[np.float64],
    voxel_xy: tuple[float, float],
    origin_xy: tuple[float, float],
    out: npt.NDArray[np.float32] | None = None,
) -> npt.NDArray[np.float32]:
    """The paper's ``BEV_G``: each of ``bevs`` (B, C, X, Y) float32 warped with
    ``warp_bev(bevs[k], relative_poses(poses)[k])`` into the frame of the last pose, stacked
    channel-wise in frame order -> (B*C, X, Y) (frame 0's channels first, the reference's last).
    ``poses``: (B, 3) float64 odometry poses [x, y, yaw]. ``out``: a writeable C-contiguous
    float32 (B*C, X, Y) array, written and returned instead of a new one (``DtypeError``,
    ``ShapeError``, or ``InvalidValueError`` when it is not contiguous, read-only or shares
    memory with ``bevs``).
    """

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

@final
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
            row and column), shadow outside [0, 1], a non-unit ``sun_dir``, ``ground_detail``
            outside [0, 1] (the amplitude of the procedural ground grain and colour shift added to
            the albedo: 1 for the procedural world, less for a real orthophoto).
        EmptyInputError: an empty height/albedo/shadow raster.
    """

    def __new__(
        cls,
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
        ground_detail: float = 1.0,
    ) -> Self: ...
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

# --- scan -----------------------------------------------------------------------------------
# Layout: a BEV template is (C, h, w) with axis 0 along the robot's +x (forward) and axis 1 along
# +y (left); a target is a map-aligned raster (C, H, W), axis 0 east, axis 1 north. A yaw (rad)
# rotates the template counter-clockwise (forward pointing north = +pi/2).

def dense_scan(
    template: npt.NDArray[np.float32],
    template_mask: npt.NDArray[np.float32],
    target: npt.NDArray[np.float32],
    target_mask: npt.NDArray[np.float32],
    yaws: npt.NDArray[np.float64],
    normalize: str = "ncc",
    min_overlap: float = 0.5,
    canvas: int | None = None,
    method: str = "auto",
) -> npt.NDArray[np.float32]:
    """Masked correlation volume of a rotated template at every offset of the target.

    ``template (C, h, w)`` float32 with ``template_mask (h, w)`` float32 weights in [0, 1];
    ``target (C, H, W)`` float32 with ``target_mask (H, W)``; ``yaws (R,)`` float64 rad. Feature
    values under a zero mask are ignored (may be NaN). For each yaw the template is placed at the
    centre of an ``S x S`` canvas (``canvas``, default ``max(h, w)``; ``S - h`` and ``S - w``
    even) and rotated CCW about it: exact index permutations for quarter turns, mask-normalised
    bilinear interpolation for the residual in (-45, 45] deg. Returns ``(R, H - S + 1, W - S + 1)``
    float32: ``[r, u, v]`` has the canvas centre on target index ``(u + (S-1)/2, v + (S-1)/2)``.
    ``normalize="ncc"``: NCC of the per-channel-centred features over the overlap (weights
    template weight x target mask; means and variances per channel normalised by the valid
    weight n; a flat side scores 0), in [-1, 1]; ``"dot"``: weighted mean dot product. Offsets
    with ``n < min_overlap * sum(rotated template weight)`` are ``-inf``. ``method``: ``"fft"``,
    ``"direct"`` or ``"auto"``; same numbers. Errors: DtypeError, ShapeError, EmptyInputError,
    InvalidValueError (NaN where a mask is > 0, masks outside [0, 1], bad canvas/min_overlap/
    normalize/method)."""

def chip_scores(ground: npt.NDArray[np.float32], chips: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    """``ground (D,)`` float32 embedding dotted with ``chips (R, X, Y, D)`` float32 chip
    embeddings -> ``(R, X, Y)`` float32 (f64 sums). Non-finite inputs: InvalidValueError."""

def volume_stats(
    scores: npt.NDArray[np.float32],
    xs: npt.NDArray[np.float64],
    ys: npt.NDArray[np.float64],
    yaws: npt.NDArray[np.float64],
    temperature: float,
    top_k: int,
    nms_radius: int = 1,
) -> dict[str, npt.NDArray[np.float64] | npt.NDArray[np.float32] | npt.NDArray[np.int64] | float]:
    """Statistics of ``scores (R, X, Y)`` float32 with cell coordinates ``xs (X,)``, ``ys (Y,)``
    (e.g. world easting/northing, m) and ``yaws (R,)`` rad, all float64.

    ``prob (R, X, Y)`` = softmax(scores / temperature) over the whole volume (-inf -> 0; NaN,
    +inf or all -inf: InvalidValueError); ``mean (2,)`` and ``cov (2, 2)`` = sum p (x - mu)(x -
    mu)^T in the units/frame of xs, ys; ``yaw_mean`` (circular, rad) and ``yaw_var`` (rad^2);
    ``yaw_marginal (R,)``; ``xy_marginal (X, Y)``; peaks (best yaw per position, greedy
    suppression within ``nms_radius`` cells, Chebyshev), best first, at most ``top_k``:
    ``peak_index (k, 3)`` int64 (r, i, j), ``peak_xyyaw (k, 3)``, ``peak_score (k,)`` float32,
    ``peak_prob (k,)``."""
