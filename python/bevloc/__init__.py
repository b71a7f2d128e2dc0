"""bevloc: localize a ground robot in an aerial map by bird's-eye-view synthesis (BEVLoc).

The numeric kernels live in the Rust extension ``bevloc._core``; this package wraps them with
typed, documented functions and owns the learning (torch) and fusion (GTSAM) parts.

The public API for a robot integrator is ``bevloc.__all__``::

    m = bevloc.load_map("map.tif")
    loc = bevloc.Localizer(bevloc.LocalizerConfig(), m, bevloc.load_backend())  # no backend: classical
    for frame in bevloc.BagReader("run.bag").frames():   # or Frames built from live sensors
        est = loc.step(frame).estimate                   # a bevloc.Estimate (None until initialised)

The errors (``bevloc.ConfigError``, ...; all in ``bevloc.errors``), the pose types and the thread
controls are imported with the package. The rest (``Localizer``, ``AerialMap``, ``BagReader``,
...) is imported on first use, through the module ``__getattr__`` below (PEP 562): this is the one
lazy place of the package, so that ``import bevloc`` stays light (no GTSAM, rasterio or rosbags;
never torch) for the command line and for the submodules, which all import this package first.
``tests/test_layers.py`` checks that every name of ``__all__`` resolves and that none loads torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from . import _core, errors
from ._core import get_num_threads, set_num_threads
from .errors import (
    BagError,
    BevlocError,
    CheckpointError,
    ConfigError,
    CorruptBagError,
    DtypeError,
    EmptyInputError,
    EncodingError,
    InvalidValueError,
    KernelPanicError,
    MapError,
    OutOfBoundsError,
    ShapeError,
    TopicNotFoundError,
    TransformNotFoundError,
)
from .grid import GridSpec
from .types import Estimate, Registration

if TYPE_CHECKING:  # what __getattr__ serves, for type checkers
    from .backends import load_backend
    from .io import BagReader
    from .io.frame import Frame, GpsFix
    from .localize.localizer import Localizer, LocalizerConfig, StepResult, load_localizer_config
    from .maps import AerialMap, load_map

__version__ = _core.__version__

#: public name -> the module that defines it (imported on first access)
_LAZY = {
    "Localizer": "bevloc.localize.localizer",
    "LocalizerConfig": "bevloc.localize.localizer",
    "StepResult": "bevloc.localize.localizer",
    "load_localizer_config": "bevloc.localize.localizer",
    "AerialMap": "bevloc.maps",
    "load_map": "bevloc.maps",
    "BagReader": "bevloc.io",
    "Frame": "bevloc.io.frame",
    "GpsFix": "bevloc.io.frame",
    "load_backend": "bevloc.backends",
}

__all__ = [
    # localizing
    "Localizer",
    "LocalizerConfig",
    "StepResult",
    "load_localizer_config",
    "load_backend",
    # inputs and outputs
    "AerialMap",
    "load_map",
    "BagReader",
    "Frame",
    "GpsFix",
    "Estimate",
    "Registration",
    "GridSpec",
    # errors
    "errors",
    *errors.__all__,
    # the native kernels' threads
    "get_num_threads",
    "set_num_threads",
    "__version__",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups find it without calling __getattr__
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
