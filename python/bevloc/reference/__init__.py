"""Plain numpy implementations of the native kernels: the truth tests and benchmarks check the
Rust code against. Written for clarity (vectorised, float64 internally), not speed."""

from . import geometry

__all__ = ["geometry"]
