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
