"""Test oracles, outside the package: plain numpy (and OpenCV) implementations of the native
kernels (``geometry``, ``render``, ``scan``, ``tiling``), the truth that tests and benchmarks check
the Rust code against, written for clarity, not speed; and ``fusion_sim``, a simulated drive
(odometry, registrations) for the fusion tests and benchmark.

Tests import them as ``reference.geometry`` etc. (pytest puts ``tests/`` on ``sys.path``);
benchmarks insert the repository's ``tests/`` into ``sys.path`` first. Nothing in ``bevloc``
imports them.
"""
