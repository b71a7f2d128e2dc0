"""Plain numpy / OpenCV reference implementations of the native kernels, used by the tests and
the benchmarks to check and time the Rust code. Not optimised and not part of the public API."""
