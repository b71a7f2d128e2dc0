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
