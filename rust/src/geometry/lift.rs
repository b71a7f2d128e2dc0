//! The fused lifting path: depth + features -> BEV in one call, without materialising points.
//!
//! Identical (bit for bit) to `unproject -> voxelize -> pool_bev` with the features reshaped to
//! `(N, C)`: each cell's point is computed by the same functions, then pooled by the same kernel
//! reading the channel-major feature map in place.

use rayon::prelude::*;

use super::camera::{CellRays, DepthImage, DepthRange, Intrinsics};
use super::grid::GridSpec;
use super::pool::{pool_bev, Bev, Features};
use super::se::Rigid3;
use super::voxel::voxel_of_point;
use crate::error::{BevlocError, Result};

/// Flat voxel index of every feature cell of `depth` (row-major `(H', W')`, `-1` = none).
pub fn cell_voxels(depth: &DepthImage, k: &Intrinsics, range: &DepthRange, t_grid_cam: &Rigid3, grid: &GridSpec) -> Result<Vec<i64>> {
    let (rows, cols) = depth.cells();
    let mut idx = vec![-1i64; rows * cols];
    let rays = CellRays::new(depth, k);
    crate::parallel::install("lift_bev", || {
        idx.par_chunks_mut(cols).enumerate().for_each(|(vc, row)| {
            for (uc, d) in row.iter_mut().enumerate() {
                if let Some(p) = rays.cell_point(depth, range, uc, vc) {
                    *d = voxel_of_point(p, t_grid_cam, grid);
                }
            }
        });
        Ok(())
    })?;
    Ok(idx)
}

/// Lift a feature map `(C, H', W')` (row-major, `features[c, v', u']`) with the depth image it
/// was computed from into a BEV `(C, nx, ny)` of per-voxel means max-pooled over z pillars.
pub fn lift_bev(
    features: &[f32],
    channels: usize,
    depth: &DepthImage,
    k: &Intrinsics,
    range: &DepthRange,
    t_grid_cam: &Rigid3,
    grid: &GridSpec,
) -> Result<Bev> {
    let (rows, cols) = depth.cells();
    if features.len() != channels * rows * cols {
        return Err(BevlocError::shape(
            "features",
            format!("({channels}, {rows}, {cols}) = (C, H // stride, W // stride)"),
            format!("{} values", features.len()),
        ));
    }
    let f = Features::channel_major(features, channels, rows * cols)?;
    let idx = cell_voxels(depth, k, range, t_grid_cam, grid)?;
    pool_bev(&f, &idx, grid.shape)
}

#[cfg(test)]
mod tests {
    use super::super::camera::unproject;
    use super::super::voxel::voxelize;
    use super::*;

    #[test]
    fn fused_equals_composed_bit_for_bit() {
        let (h, w, s, c) = (48usize, 64usize, 4usize, 19usize);
        let depth: Vec<f32> = (0..h * w).map(|q| if q % 13 == 0 { f32::NAN } else { 0.5 + ((q * 37) % 200) as f32 * 0.05 }).collect();
        let img = DepthImage::new(&depth, h, w, s as i64).unwrap();
        let k = Intrinsics::from_matrix([[40.0, 0.0, 31.5], [0.0, 40.0, 23.5], [0.0, 0.0, 1.0]]).unwrap();
        let range = DepthRange::new(0.3, 9.0).unwrap();
        let t = Rigid3::from_matrix([[0.0, 0.0, 1.0, 0.1], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.2], [0.0, 0.0, 0.0, 1.0]], "T_grid_cam").unwrap();
        let grid = GridSpec::new([0.3, 0.3, 3.0], [32, 32, 5], [-4.8, -4.8, -7.5]).unwrap();
        let n = (h / s) * (w / s);
        let feats: Vec<f32> = (0..c * n).map(|q| ((q * 7) % 23) as f32 - 11.0).collect();
        let fused = lift_bev(&feats, c, &img, &k, &range, &t, &grid).unwrap();

        let pts = unproject(&img, &k, &range).unwrap();
        let idx = voxelize(&pts.points, Some(&pts.valid), &t, &grid).unwrap();
        let nc: Vec<f32> = (0..n * c).map(|q| feats[(q % c) * n + q / c]).collect();
        let composed = pool_bev(&Features::point_major(&nc, n, c).unwrap(), &idx, grid.shape).unwrap();
        assert_eq!(fused, composed);
        assert!(fused.occupancy.iter().filter(|&&o| o).count() > 10);
        // The robot's voxel gets nothing from the NaN depths: no point is closer than 0.3 m.
        let robot = grid.voxel_of([0.0, 0.0, 0.0]);
        assert!(!idx.contains(&robot));
    }

    #[test]
    fn feature_map_of_the_wrong_size_is_a_shape_error() {
        let depth = vec![1.0f32; 16];
        let img = DepthImage::new(&depth, 4, 4, 2).unwrap();
        let k = Intrinsics::from_matrix([[4.0, 0.0, 2.0], [0.0, 4.0, 2.0], [0.0, 0.0, 1.0]]).unwrap();
        let t = Rigid3::from_matrix([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]], "T").unwrap();
        let grid = GridSpec::new([1.0; 3], [4, 4, 4], [-2.0; 3]).unwrap();
        let e = lift_bev(&[0.0; 6], 2, &img, &k, &DepthRange::new(0.0, f64::INFINITY).unwrap(), &t, &grid).unwrap_err();
        assert!(matches!(&e, BevlocError::Shape { arg, .. } if arg == "features"), "{e:?}");
    }
}
