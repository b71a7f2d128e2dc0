"""Training: configuration, the loop with exact resume, and the BEVLoc objective.

Needs torch (``pip install bevloc[train]``). The names below are imported on first use, so the
``bevloc`` command line (which imports ``bevloc.train.cli`` and ``bevloc.train.export`` to build
its parser) works without torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "BEVLocObjective",
    "NonFiniteLossError",
    "TrainConfig",
    "TrainResult",
    "TrainSamples",
    "Trainer",
    "ValidationConfig",
    "chip_geometry",
    "collate",
    "validate",
]

_LAZY = {
    "TrainConfig": ".config",
    "NonFiniteLossError": ".loop",
    "Trainer": ".loop",
    "TrainResult": ".loop",
    "BEVLocObjective": ".objective",
    "TrainSamples": ".samples",
    "chip_geometry": ".samples",
    "collate": ".samples",
    "ValidationConfig": ".validate",
    "validate": ".validate",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
