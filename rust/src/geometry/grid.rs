//! The voxel grid around the robot, in the grid frame (= robot body frame `base`, FLU).
//!
//! Voxel `(i, j, k)` covers `[x0 + i·vx, x0 + (i+1)·vx) × [y0 + j·vy, …) × [z0 + k·vz, …)` with
//! `origin = (x0, y0, z0)`; its flat index is `(i·ny + j)·nz + k` (z fastest, so a pillar is a
//! contiguous run of `nz` indices). The defaults (paper: 0.3 × 0.3 × 3 m voxels, 107 × 107 × 5,
//! robot at the centre) live in `bevloc.grid.GridSpec`; the kernels take every value explicitly.

use crate::error::{BevlocError, Result};

/// A validated regular voxel grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Voxel edge lengths `(vx, vy, vz)`, metres, finite and > 0.
    pub voxel_size: [f64; 3],
    /// Voxel counts `(nx, ny, nz)`, each >= 1.
    pub shape: [usize; 3],
    /// Grid-frame coordinates (m) of the min corner of voxel `(0, 0, 0)`, finite.
    pub origin: [f64; 3],
}

/// Largest number of voxels a grid may have (the pooling kernels keep one counter per voxel).
pub const MAX_VOXELS: usize = 1 << 31;

impl GridSpec {
    /// Validate and build a grid. `shape` is signed so that negative Python ints get a typed error.
    pub fn new(voxel_size: [f64; 3], shape: [i64; 3], origin: [f64; 3]) -> Result<Self> {
        if !voxel_size.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(BevlocError::value("voxel_size", format!("every value must be finite and > 0, got {voxel_size:?}")));
        }
        if !origin.iter().all(|o| o.is_finite()) {
            return Err(BevlocError::value("origin", format!("every value must be finite, got {origin:?}")));
        }
        let shape = Self::checked_shape(shape)?;
        Ok(Self { voxel_size, shape, origin })
    }

    /// Validate voxel counts alone (pooling needs only the shape).
    pub fn checked_shape(shape: [i64; 3]) -> Result<[usize; 3]> {
        if shape.iter().any(|&n| n < 1) {
            return Err(BevlocError::value("shape", format!("every voxel count must be >= 1, got {shape:?}")));
        }
        let total = shape.iter().try_fold(1u128, |acc, &n| Some(acc * n as u128)).unwrap_or(u128::MAX);
        if total > MAX_VOXELS as u128 {
            return Err(BevlocError::value("shape", format!("at most {MAX_VOXELS} voxels, got {shape:?} = {total}")));
        }
        Ok([shape[0] as usize, shape[1] as usize, shape[2] as usize])
    }

    /// `nx · ny · nz`.
    #[inline]
    pub fn num_voxels(&self) -> usize {
        self.shape[0] * self.shape[1] * self.shape[2]
    }

    /// Flat voxel index of a grid-frame point, `-1` if it is non-finite or outside the grid.
    /// `i = floor((x - x0) / vx)` (a true division, so that boundaries agree with numpy).
    #[inline]
    pub fn voxel_of(&self, p: [f64; 3]) -> i64 {
        let mut flat = 0i64;
        for (((&x, &o), &v), &n) in p.iter().zip(&self.origin).zip(&self.voxel_size).zip(&self.shape) {
            let f = (x - o) / v;
            // `0 <= f < n` is exactly `0 <= floor(f) < n`, and then truncation is the floor
            // (cheaper than `floor`, which baseline x86-64 has no instruction for). NaN fails.
            if !(f >= 0.0 && f < n as f64) {
                return -1;
            }
            flat = flat * n as i64 + f as i64;
        }
        flat
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> GridSpec {
        GridSpec::new([0.3, 0.3, 3.0], [107, 107, 5], [-16.05, -16.05, -7.5]).unwrap()
    }

    #[test]
    fn a_point_lands_in_the_voxel_computed_by_hand() {
        let g = paper();
        // x = 1.0: (1.0 + 16.05) / 0.3 = 56.83 -> i = 56; y = -2.0: 14.05/0.3 = 46.83 -> j = 46;
        // z = 0.5: 8.0 / 3 = 2.67 -> k = 2.
        assert_eq!(g.voxel_of([1.0, -2.0, 0.5]), (56 * 107 + 46) * 5 + 2);
        // The robot (grid-frame origin) is in the central voxel.
        assert_eq!(g.voxel_of([0.0, 0.0, 0.0]), (53 * 107 + 53) * 5 + 2);
    }

    #[test]
    fn outside_or_non_finite_is_minus_one() {
        let g = paper();
        assert_eq!(g.voxel_of([16.06, 0.0, 0.0]), -1);
        assert_eq!(g.voxel_of([-16.06, 0.0, 0.0]), -1);
        assert_eq!(g.voxel_of([0.0, 0.0, 7.5]), -1); // max face is exclusive
        assert_eq!(g.voxel_of([0.0, 0.0, -7.5]), (53 * 107 + 53) * 5);
        assert_eq!(g.voxel_of([f64::NAN, 0.0, 0.0]), -1);
        assert_eq!(g.voxel_of([0.0, f64::INFINITY, 0.0]), -1);
    }

    #[test]
    fn bad_grids_are_rejected_with_the_argument_named() {
        let e = GridSpec::new([0.3, 0.0, 3.0], [1, 1, 1], [0.0; 3]).unwrap_err();
        assert!(matches!(&e, BevlocError::Value { arg, .. } if arg == "voxel_size"), "{e:?}");
        let e = GridSpec::new([0.3; 3], [1, -2, 1], [0.0; 3]).unwrap_err();
        assert!(matches!(&e, BevlocError::Value { arg, .. } if arg == "shape"), "{e:?}");
        let e = GridSpec::new([0.3; 3], [1 << 20, 1 << 20, 1 << 20], [0.0; 3]).unwrap_err();
        assert!(matches!(&e, BevlocError::Value { arg, .. } if arg == "shape"), "{e:?}");
        let e = GridSpec::new([0.3; 3], [1, 1, 1], [f64::NAN, 0.0, 0.0]).unwrap_err();
        assert!(matches!(&e, BevlocError::Value { arg, .. } if arg == "origin"), "{e:?}");
    }
}
