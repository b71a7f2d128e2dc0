//! Points in the camera frame -> flat voxel indices of the grid (`-1` = invalid or outside).
//!
//! `p_grid = T_grid_cam · p_cam`, evaluated in f64 from the f32 points. A point that is
//! non-finite, masked out by `valid`, or outside the grid gets `-1`: invalid depth never lands in
//! the robot's voxel (it is never replaced by a zero point).

use rayon::prelude::*;

use super::grid::GridSpec;
use super::se::Rigid3;
use crate::error::{BevlocError, Result};

/// Points per parallel task.
const CHUNK: usize = 4096;

/// Flat voxel index of one camera-frame point (`-1` when non-finite or outside).
#[inline]
pub fn voxel_of_point(p: [f32; 3], t_grid_cam: &Rigid3, grid: &GridSpec) -> i64 {
    if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
        return -1;
    }
    grid.voxel_of(t_grid_cam.apply(p))
}

/// Voxel index of each of the `N` points (`points` is `(N, 3)` row-major); `valid`, if given,
/// has `N` entries and `false` forces `-1`.
pub fn voxelize(points: &[f32], valid: Option<&[bool]>, t_grid_cam: &Rigid3, grid: &GridSpec) -> Result<Vec<i64>> {
    if !points.len().is_multiple_of(3) {
        return Err(BevlocError::shape("points", "(N, 3)", format!("{} values", points.len())));
    }
    let n = points.len() / 3;
    if let Some(v) = valid {
        if v.len() != n {
            return Err(BevlocError::shape("valid", format!("({n},) like points"), format!("({},)", v.len())));
        }
    }
    let mut out = vec![-1i64; n];
    crate::parallel::install("voxelize", || {
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, dst)| {
            let base = c * CHUNK;
            for (o, d) in dst.iter_mut().enumerate() {
                let i = base + o;
                if valid.is_none_or(|v| v[i]) {
                    *d = voxel_of_point([points[3 * i], points[3 * i + 1], points[3 * i + 2]], t_grid_cam, grid);
                }
            }
        });
        Ok(())
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Camera 1 m above the base looking forward: x_base = z_cam, y_base = -x_cam, z_base = 1 - y_cam.
    pub(crate) fn t_base_cam() -> Rigid3 {
        Rigid3::from_matrix([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]], "T_grid_cam").unwrap()
    }

    fn grid() -> GridSpec {
        GridSpec::new([0.3, 0.3, 3.0], [107, 107, 5], [-16.05, -16.05, -7.5]).unwrap()
    }

    #[test]
    fn a_camera_point_lands_in_its_voxel() {
        // Camera point (0.5, 0.2, 4.0) -> base (4.0, -0.5, 0.8): i = floor(20.05/0.3) = 66,
        // j = floor(15.55/0.3) = 51, k = floor(8.3/3) = 2.
        let idx = voxelize(&[0.5, 0.2, 4.0], None, &t_base_cam(), &grid()).unwrap();
        assert_eq!(idx, vec![(66 * 107 + 51) * 5 + 2]);
    }

    #[test]
    fn invalid_points_never_reach_the_robot_voxel() {
        let robot = grid().voxel_of([0.0, 0.0, 0.0]);
        let pts = [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 0.0, 0.0, f32::INFINITY, 1.0, 1.0, 1.0, 0.0, 0.0, 100.0];
        let valid = [false, true, true, true, true];
        let idx = voxelize(&pts, Some(&valid), &t_base_cam(), &grid()).unwrap();
        assert_eq!(idx[..3], [-1, -1, -1]);
        assert!(idx[3] >= 0 && idx[3] != robot);
        assert_eq!(idx[4], -1); // 100 m ahead: outside
        assert!(!idx.contains(&robot));
    }

    #[test]
    fn many_points_in_parallel_agree_with_the_scalar_path() {
        let pts: Vec<f32> = (0..3 * 10_000).map(|i| ((i * 7919) % 2000) as f32 / 50.0 - 20.0).collect();
        let idx = voxelize(&pts, None, &t_base_cam(), &grid()).unwrap();
        for (i, &v) in idx.iter().enumerate() {
            assert_eq!(v, voxel_of_point([pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]], &t_base_cam(), &grid()));
        }
        assert!(idx.iter().any(|&v| v >= 0) && idx.iter().any(|&v| v < 0));
    }

    #[test]
    fn mask_of_wrong_length_is_a_shape_error() {
        let e = voxelize(&[0.0; 6], Some(&[true]), &t_base_cam(), &grid()).unwrap_err();
        assert!(matches!(&e, BevlocError::Shape { arg, .. } if arg == "valid"), "{e:?}");
    }
}
