"""bevloc: localize a ground robot in an aerial map by bird's-eye-view synthesis (BEVLoc).

The numeric kernels live in the Rust extension ``bevloc._core``; this package wraps them with
typed, documented functions and owns the learning (torch) and fusion (GTSAM) parts.
"""

from __future__ import annotations

from . import _core, errors
from ._core import get_num_threads, set_num_threads
from .grid import GridSpec

__version__ = _core.__version__

__all__ = ["GridSpec", "errors", "get_num_threads", "set_num_threads", "__version__"]
