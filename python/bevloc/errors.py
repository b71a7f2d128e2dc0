"""Every exception bevloc raises, defined once.

The Rust kernels raise these same classes (the binding layer looks them up here by name), so
``except bevloc.errors.ShapeError`` catches a bad shape whether Python or Rust noticed it.
Each class also derives from the built-in exception a caller would expect (``ValueError``,
``TypeError``, ...), so generic handlers keep working.
"""

from __future__ import annotations

__all__ = [
    "BevlocError",
    "ShapeError",
    "DtypeError",
    "InvalidValueError",
    "EmptyInputError",
    "OutOfBoundsError",
    "KernelPanicError",
    "BagError",
    "TopicNotFoundError",
    "EncodingError",
    "CorruptBagError",
    "TransformNotFoundError",
    "MapError",
    "CheckpointError",
    "ConfigError",
]


class BevlocError(Exception):
    """Base class of every bevloc error."""


class ShapeError(BevlocError, ValueError):
    """An array has the wrong number of dimensions or wrong extents."""


class DtypeError(BevlocError, TypeError):
    """An array has the wrong element type (bevloc never casts silently)."""


class InvalidValueError(BevlocError, ValueError):
    """A value is outside its domain: NaN intrinsics, a non-rigid transform, a negative size."""


class EmptyInputError(BevlocError, ValueError):
    """An input that must hold at least one element is empty."""


class OutOfBoundsError(BevlocError, ValueError):
    """A requested region lies outside the data, e.g. a robot position outside the aerial map."""


class KernelPanicError(BevlocError, RuntimeError):
    """A native kernel failed internally (a bug in bevloc: please report it)."""


class BagError(BevlocError):
    """A problem reading or writing a ROS bag."""


class TopicNotFoundError(BagError, KeyError):
    """A requested topic is not in the bag; the message lists the topics that are."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class EncodingError(BagError, ValueError):
    """An image message uses an encoding bevloc does not read."""


class CorruptBagError(BagError):
    """A bag is truncated or damaged; the message names the file and where the damage starts."""


class TransformNotFoundError(BagError, LookupError):
    """No chain of static transforms connects two frames (e.g. the robot base and the camera)."""


class MapError(BevlocError, ValueError):
    """An aerial map file is missing its georeference or is otherwise unusable."""


class CheckpointError(BevlocError, ValueError):
    """A model checkpoint is unreadable or does not match the configuration."""


class ConfigError(BevlocError, ValueError):
    """A configuration value is invalid; the message names the field."""
