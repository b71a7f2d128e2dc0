//! Correlation scanning over (x, y, yaw): chip and dense modes, softmax, peaks, weighted mean and
//! covariance of the volume.
//!
//! * [`rotate`]: a BEV template rotated CCW by a yaw — exact index permutations for the multiples
//!   of 90 degrees, bilinear interpolation only for the residual angle in (-45, 45] degrees.
//! * [`dense`]: masked normalised cross-correlation (or masked mean dot product) of a rotated
//!   template against a map-aligned raster at every offset, for every yaw, by FFT or directly.
//! * [`chip`]: dot products of one ground embedding with embeddings of aerial chips.
//! * [`stats`]: softmax of a score volume, non-maximum-suppressed peaks, mean, covariance and
//!   marginals.
//!
//! Layouts are row-major slices with explicit shapes; every array follows the BEV layout of
//! `lib.rs`: axis 0 along +x (template: forward; target: east), axis 1 along +y (template: left;
//! target: north). Yaw is counter-clockwise, radians.

pub mod chip;
pub mod dense;
mod fft2;
pub mod rotate;
pub mod stats;

pub use chip::chip_scores;
pub use dense::{dense_scan, DenseScan, Method, Normalize, ScanParams};
pub use rotate::{rotate_template, split_yaw, Canvas, Rotated};
pub use stats::{volume_stats, VolumeStats};
