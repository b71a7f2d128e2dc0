//! The two views of a scene: a pinhole RGB-D camera and an orthographic top-down (aerial) image.
//! Both are parallel over image rows inside the bevloc pool.

use rayon::prelude::*;

use crate::error::{BevlocError, Result};
use crate::parallel;

use super::raycast::{trace, Part};
use super::scene::Scene;
use super::shade::{haze, sky, surface, top_surface, Rgb};

/// A validated pinhole camera: `T_world_cam` (camera optical frame → world) and intrinsics.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    /// Rotation world←cam, row-major.
    pub r: [[f64; 3]; 3],
    /// Camera centre in the world, m.
    pub t: [f64; 3],
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Skew `K[0, 1]`.
    pub s: f64,
}

impl Camera {
    /// Check that `t_world_cam` (row-major 4×4) is a rigid transform and `k` (row-major 3×3) an
    /// upper-triangular intrinsic matrix with positive focal lengths.
    pub fn new(t_world_cam: &[f64; 16], k: &[f64; 9]) -> Result<Self> {
        if t_world_cam.iter().any(|v| !v.is_finite()) {
            return Err(BevlocError::value("T_world_cam", "must be finite"));
        }
        let m = t_world_cam;
        if m[12].abs() > 1e-9 || m[13].abs() > 1e-9 || m[14].abs() > 1e-9 || (m[15] - 1.0).abs() > 1e-9 {
            return Err(BevlocError::value("T_world_cam", format!("last row must be [0, 0, 0, 1], got {:?}", &m[12..16])));
        }
        let r = [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]];
        // RᵀR = I and det R = +1.
        let mut err: f64 = 0.0;
        for a in 0..3 {
            for b in 0..3 {
                let d: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
                err = err.max((d - if a == b { 1.0 } else { 0.0 }).abs());
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if err > 1e-5 || det < 0.0 {
            return Err(BevlocError::value("T_world_cam", format!("rotation block is not a rotation (|RᵀR − I| = {err:.2e}, det = {det:.4})")));
        }
        if k.iter().any(|v| !v.is_finite()) {
            return Err(BevlocError::value("K", "must be finite"));
        }
        if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(BevlocError::value("K", format!("must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {k:?}")));
        }
        if k[0] <= 0.0 || k[4] <= 0.0 {
            return Err(BevlocError::value("K", format!("focal lengths must be > 0, got fx={}, fy={}", k[0], k[4])));
        }
        Ok(Self { r, t: [m[3], m[7], m[11]], fx: k[0], fy: k[4], cx: k[2], cy: k[5], s: k[1] })
    }

    /// World direction of pixel `(u, v)`: `R·K⁻¹·(u, v, 1)`, so its optical-frame z is 1.
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        let y = (v - self.cy) / self.fy;
        let x = (u - self.cx - self.s * y) / self.fx;
        let r = &self.r;
        [r[0][0] * x + r[0][1] * y + r[0][2], r[1][0] * x + r[1][1] * y + r[1][2], r[2][0] * x + r[2][1] * y + r[2][2]]
    }
}

#[inline]
fn to_u8(c: Rgb) -> [u8; 3] {
    [(c[0].clamp(0.0, 1.0) * 255.0 + 0.5) as u8, (c[1].clamp(0.0, 1.0) * 255.0 + 0.5) as u8, (c[2].clamp(0.0, 1.0) * 255.0 + 0.5) as u8]
}

fn check_size(width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(BevlocError::value("width/height", format!("image size must be >= 1, got {width}x{height}")));
    }
    if width > 1 << 15 || height > 1 << 15 {
        return Err(BevlocError::value("width/height", format!("image size must be <= 32768, got {width}x{height}")));
    }
    Ok(())
}

/// Render the camera: `(rgb, depth)` with `rgb` row-major `height × width × 3` and `depth` the
/// optical-frame z (m) per pixel, `+inf` where nothing is hit within `max_range` metres along
/// the ray.
pub fn render_camera(scene: &Scene, cam: &Camera, width: usize, height: usize, max_range: f64) -> Result<(Vec<u8>, Vec<f32>)> {
    check_size(width, height)?;
    if !max_range.is_finite() || max_range <= 0.0 {
        return Err(BevlocError::value("max_range", format!("must be finite and > 0, got {max_range}")));
    }
    let mut rgb = vec![0u8; width * height * 3];
    let mut depth = vec![f32::INFINITY; width * height];
    let pixel_angle = 1.0 / cam.fx.min(cam.fy);
    parallel::install("render_camera", || {
        rgb.par_chunks_mut(width * 3).zip(depth.par_chunks_mut(width)).enumerate().for_each(|(row, (rgb_row, depth_row))| {
            for col in 0..width {
                let d = cam.ray(col as f64, row as f64);
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                let unit = [d[0] / len, d[1] / len, d[2] / len];
                let t1 = max_range / len;
                let c = match trace(scene, cam.t, d, 0.0, t1) {
                    Some(hit) => {
                        depth_row[col] = hit.t as f32;
                        let p = [cam.t[0] + hit.t * d[0], cam.t[1] + hit.t * d[1], cam.t[2] + hit.t * d[2]];
                        let dist = hit.t * len;
                        let cos = (hit.normal[0] * unit[0] + hit.normal[1] * unit[1] + hit.normal[2] * unit[2]).abs().max(0.2);
                        let footprint = dist * pixel_angle / cos;
                        let c = surface(scene, &hit, p, footprint, true);
                        haze(&scene.light, c, dist, max_range)
                    }
                    None => sky(&scene.light, cam.t, unit, pixel_angle),
                };
                rgb_row[col * 3..col * 3 + 3].copy_from_slice(&to_u8(c));
            }
        });
        Ok(())
    })?;
    Ok((rgb, depth))
}

/// Render the orthographic top-down view: pixel `(r, c)` centre at
/// `x = x_min + (c + 0.5)·res`, `y = y_max − (r + 0.5)·res` (north-up), the highest surface
/// shaded with the scene's sun and `shadow`. Row-major `height × width × 3`.
pub fn render_ortho(scene: &Scene, x_min: f64, y_max: f64, width: usize, height: usize, resolution: f64) -> Result<Vec<u8>> {
    check_size(width, height)?;
    if !resolution.is_finite() || resolution <= 0.0 {
        return Err(BevlocError::value("resolution", format!("must be finite and > 0, got {resolution}")));
    }
    if !x_min.is_finite() || !y_max.is_finite() {
        return Err(BevlocError::value("x_min/y_max", format!("must be finite, got {x_min}, {y_max}")));
    }
    let mut rgb = vec![0u8; width * height * 3];
    parallel::install("render_ortho", || {
        rgb.par_chunks_mut(width * 3).enumerate().for_each(|(row, out)| {
            let y = y_max - (row as f64 + 0.5) * resolution;
            for col in 0..width {
                let x = x_min + (col as f64 + 0.5) * resolution;
                let (hit, z) = top_surface(scene, x, y);
                // Ground shadows come from the `shadow` raster; objects trace sun rays.
                let c = surface(scene, &hit, [x, y, z], resolution, hit.part != Part::Ground);
                out[col * 3..col * 3 + 3].copy_from_slice(&to_u8(c));
            }
        });
        Ok(())
    })?;
    Ok(rgb)
}

/// Terrain height (m) at each `(x, y)` of `xy` (row-major `N × 2`), bilinear.
pub fn heights_at(scene: &Scene, xy: &[f64]) -> Result<Vec<f32>> {
    if let Some(k) = xy.iter().position(|v| !v.is_finite()) {
        return Err(BevlocError::value("xy", format!("must be finite, got {} at row {}", xy[k], k / 2)));
    }
    Ok(xy.chunks_exact(2).map(|p| scene.height_at(p[0], p[1]) as f32).collect())
}
