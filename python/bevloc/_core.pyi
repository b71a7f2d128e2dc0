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
