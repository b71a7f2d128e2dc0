"""Online localization of a ground robot in an aerial map (``Localizer``) and ``bevloc localize``."""

from .localizer import Localizer, LocalizerConfig, StepResult

__all__ = ["Localizer", "LocalizerConfig", "StepResult"]
