"""Training: configuration, the loop with exact resume, and the BEVLoc objective."""

from .config import TrainConfig
from .loop import NonFiniteLossError, Trainer, TrainResult
from .objective import BEVLocObjective
from .samples import TrainSamples, chip_geometry, collate
from .validate import ValidationConfig, validate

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
