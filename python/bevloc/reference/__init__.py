"""Plain numpy (and OpenCV) implementations of the native kernels: the truth that tests and
benchmarks check the Rust code against. Written for clarity, not speed. Import the submodule you
need (``bevloc.reference.geometry``, ``.scan``, ``.tiling``)."""
