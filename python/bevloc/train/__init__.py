"""Training: configuration, the loop with exact resume, and the BEVLoc objective."""

from .config import TrainConfig
from .loop import NonFiniteLossError, Trainer, TrainResult

__all__ = ["TrainConfig", "Trainer", "TrainResult", "NonFiniteLossError"]
