"""Plain numpy reference implementations of the Rust kernels, for tests and benchmarks only."""
