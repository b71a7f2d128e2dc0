//! Rigid transforms: SE(3) `T_target_source` (4x4, validated) and SE(2) poses `[x, y, yaw]`.
//!
//! SE(2) composition: `(a ∘ b) = (t_a + R(yaw_a) t_b, yaw_a + yaw_b)`; inverse:
//! `(−R(−yaw) t, −yaw)`. Angles are wrapped into (−π, π].

use std::f64::consts::PI;

use nalgebra::{Matrix3, Matrix4, Rotation2, Vector2, Vector3};

use crate::error::{BevlocError, Result};

/// Tolerance on `max |RᵀR − I|` for a matrix to count as a rotation.
pub const ORTHONORMAL_TOL: f64 = 1e-4;

/// A validated rigid transform (rotation + translation), applied in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid3 {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl Rigid3 {
    /// Validate a row-major 4x4 homogeneous matrix: finite, last row `[0, 0, 0, 1]`,
    /// `max |RᵀR − I| < 1e-4`, `det R > 0`. `name` is the argument named in errors.
    pub fn from_matrix(m: [[f64; 4]; 4], name: &str) -> Result<Self> {
        if !m.iter().flatten().all(|v| v.is_finite()) {
            return Err(BevlocError::value(name, format!("transform must be finite, got {m:?}")));
        }
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(BevlocError::value(name, format!("last row must be [0, 0, 0, 1], got {:?}", m[3])));
        }
        let t = Matrix4::from_fn(|r, c| m[r][c]);
        let rotation: Matrix3<f64> = t.fixed_view::<3, 3>(0, 0).into_owned();
        let err = (rotation.transpose() * rotation - Matrix3::identity()).abs().max();
        if err.is_nan() || err >= ORTHONORMAL_TOL {
            return Err(BevlocError::value(name, format!("rotation part is not orthonormal: max |R^T R - I| = {err:.3e} (tolerance {ORTHONORMAL_TOL:.0e})")));
        }
        let det = rotation.determinant();
        if det <= 0.0 {
            return Err(BevlocError::value(name, format!("rotation part must have det > 0 (a reflection otherwise), got det = {det:.6}")));
        }
        Ok(Self { rotation, translation: t.fixed_view::<3, 1>(0, 3).into_owned() })
    }

    /// `R p + t` with `p` widened to f64.
    #[inline]
    pub fn apply(&self, p: [f32; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        [
            r[(0, 0)] * x + r[(0, 1)] * y + r[(0, 2)] * z + self.translation[0],
            r[(1, 0)] * x + r[(1, 1)] * y + r[(1, 2)] * z + self.translation[1],
            r[(2, 0)] * x + r[(2, 1)] * y + r[(2, 2)] * z + self.translation[2],
        ]
    }
}

/// Wrap an angle (rad) into (−π, π] (the crate's convention, `lib.rs`): −π maps to +π, and so
/// does anything that rounds onto it (e.g. `−π − 1e-16`). NaN stays NaN.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        PI
    } else {
        w
    }
}

/// An SE(2) pose `[x, y, yaw]` (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Se2 {
    /// From `[x, y, yaw]`; every value must be finite (`name` is the argument named in errors).
    pub fn from_array(p: [f64; 3], name: &str) -> Result<Self> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(BevlocError::value(name, format!("pose [x, y, yaw] must be finite, got {p:?}")));
        }
        Ok(Self { x: p[0], y: p[1], yaw: p[2] })
    }

    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.yaw]
    }

    /// `self ∘ other` (apply `other` first), yaw wrapped.
    pub fn compose(&self, other: &Se2) -> Se2 {
        let t = Rotation2::new(self.yaw) * Vector2::new(other.x, other.y);
        Se2 { x: self.x + t.x, y: self.y + t.y, yaw: wrap_angle(self.yaw + other.yaw) }
    }

    /// The inverse pose, yaw wrapped.
    pub fn inverse(&self) -> Se2 {
        let t = Rotation2::new(-self.yaw) * Vector2::new(self.x, self.y);
        Se2 { x: -t.x, y: -t.y, yaw: wrap_angle(-self.yaw) }
    }

    /// `R(yaw) p + t` for a 2-D point.
    #[inline]
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }
}

/// `T_k_ref = inv(T_odom_k) ∘ T_odom_ref` for every pose, `ref` = the last one.
/// `poses[k] = T_odom_base_k`; the last output is `[0, 0, 0]`.
pub fn relative_poses(poses: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
    let poses = poses.iter().map(|p| Se2::from_array(*p, "poses")).collect::<Result<Vec<_>>>()?;
    let reference = *poses.last().ok_or_else(|| BevlocError::empty("poses"))?;
    Ok(poses.iter().map(|p| p.inverse().compose(&reference).to_array()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use rand::{Rng, SeedableRng};

    #[test]
    fn wrap_angle_range() {
        assert_relative_eq!(wrap_angle(PI), PI);
        assert_relative_eq!(wrap_angle(-PI), PI);
        assert_relative_eq!(wrap_angle(3.0 * PI / 2.0), -PI / 2.0, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(-7.0), -7.0 + 2.0 * PI, epsilon = 1e-12);
        assert_eq!(wrap_angle(0.0), 0.0);
        // exactly at the seam, and values that round onto it from either side
        assert_eq!(wrap_angle(-PI), PI);
        for k in -50..=50 {
            let a = PI + 2.0 * PI * k as f64;
            for x in [a, f64::from_bits(a.to_bits() + 1), f64::from_bits(a.to_bits() - 1), -a] {
                let w = wrap_angle(x);
                assert!(w > -PI && w <= PI, "wrap_angle({x:e}) = {w:e}");
            }
        }
        assert!(wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn relative_poses_match_the_direct_formula() {
        // Direct formula: R_k^T (t_ref - t_k), yaw_ref - yaw_k.
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let poses: Vec<[f64; 3]> = (0..20).map(|_| [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0), rng.random_range(-4.0..4.0)]).collect();
        let rel = relative_poses(&poses).unwrap();
        let r = poses[19];
        for (p, q) in poses.iter().zip(&rel) {
            let (s, c) = p[2].sin_cos();
            let (dx, dy) = (r[0] - p[0], r[1] - p[1]);
            assert_relative_eq!(q[0], c * dx + s * dy, epsilon = 1e-9);
            assert_relative_eq!(q[1], -s * dx + c * dy, epsilon = 1e-9);
            assert_relative_eq!(q[2], wrap_angle(r[2] - p[2]), epsilon = 1e-12);
            // And composing back gives the reference.
            let back = Se2::from_array(*p, "p").unwrap().compose(&Se2::from_array(*q, "q").unwrap());
            assert_relative_eq!(back.x, r[0], epsilon = 1e-9);
            assert_relative_eq!(back.y, r[1], epsilon = 1e-9);
            assert_relative_eq!(wrap_angle(back.yaw - r[2]), 0.0, epsilon = 1e-12);
        }
        assert_eq!(rel[19], [0.0, 0.0, 0.0]);
    }

    #[test]
    fn quarter_turn_by_hand() {
        // Robot at the origin facing +y, reference 1 m ahead of it (at (0, 1)) facing +y: in the
        // first frame the reference is at (1, 0) with yaw 0.
        let rel = relative_poses(&[[0.0, 0.0, PI / 2.0], [0.0, 1.0, PI / 2.0]]).unwrap();
        assert_relative_eq!(rel[0][0], 1.0, epsilon = 1e-12);
        assert_relative_eq!(rel[0][1], 0.0, epsilon = 1e-12);
        assert_relative_eq!(rel[0][2], 0.0, epsilon = 1e-12);
    }

    #[test]
    fn rigid_validation() {
        let mut m = [[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 2.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]];
        let t = Rigid3::from_matrix(m, "T").unwrap();
        assert_eq!(t.apply([1.0, 1.0, 1.0]), [2.0, 3.0, 4.0]);
        m[0][0] = 2.0;
        assert!(matches!(Rigid3::from_matrix(m, "T_grid_cam"), Err(BevlocError::Value { arg, .. }) if arg == "T_grid_cam"));
        m[0][0] = -1.0; // a reflection
        let e = Rigid3::from_matrix(m, "T").unwrap_err();
        assert!(e.to_string().contains("det"), "{e}");
        m[0][0] = 1.0;
        m[3][0] = 0.5;
        assert!(Rigid3::from_matrix(m, "T").is_err());
        m[3][0] = 0.0;
        m[1][3] = f64::NAN;
        assert!(Rigid3::from_matrix(m, "T").is_err());
        assert!(matches!(relative_poses(&[]), Err(BevlocError::Empty { .. })));
        assert!(relative_poses(&[[0.0, f64::NAN, 0.0]]).is_err());
    }
}
