//! bevloc-core: the numeric kernels behind the `bevloc` Python package.
//!
//! The algorithm modules (`geometry`, `tiling`, `scan`, `render`) are plain Rust and never see
//! pyo3: `cargo test` runs without a Python interpreter. The `py` module, compiled only with the
//! `python` feature (maturin turns it on), is the single place that touches pyo3/numpy.
//!
//! # Conventions (defined here once; every module follows them)
//! * Units are SI: metres, radians, seconds.
//! * Angles (yaw, yaw differences) are wrapped into the half-open interval (−π, π]: −π is
//!   reported as +π, the value `atan2` gives for a heading due west. One function does it,
//!   `geometry::wrap_angle` (Python: `bevloc.types.wrap_angle`, the same arithmetic); every yaw
//!   bevloc returns (poses, registrations, estimates, interpolated odometry) passes through it.
//! * Map/world frame: ENU — x east, y north, z up; yaw is counter-clockwise from east. On the Python
//!   side this is the map's working CRS, metric and true to scale (`python/bevloc/maps/crs.py`).
//! * Robot body frame (`base`): FLU — x forward, y left, z up (REP 103).
//! * Camera optical frame (`cam`): x right, y down, z forward (REP 103 `_optical` suffix).
//! * A transform `T_target_source` maps coordinates expressed in `source` into `target`:
//!   `p_target = T_target_source * p_source`. 4x4 homogeneous SE(3) matrices, row-major.
//!   SE(2) poses are `[x, y, yaw]`.
//! * Pixels: `(u, v)` = (column, row); the centre of pixel `(u, v)` is at `(u, v)` (OpenCV/ROS).
//! * BEV layout `(C, X, Y)`: index `i` runs along the grid frame's +x (forward), `j` along +y
//!   (left); cell `(i, j)` covers `x ∈ [x0 + i·vx, x0 + (i+1)·vx)`, `y ∈ [y0 + j·vy, …)`, with
//!   `(x0, y0, z0)` the grid origin (see `geometry::grid::GridSpec`).
//! * Floating point data is `f32`; indices are `i64` with `-1` meaning "none/invalid".

pub mod error;
pub mod geometry;
pub mod parallel;
pub mod render;
pub mod scan;
pub mod tiling;

#[cfg(feature = "python")]
mod py;

pub use error::{BevlocError, Result};
