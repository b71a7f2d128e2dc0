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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::render::scene::{Lighting, RasterIn};

    /// A deterministic forest world of `size` metres with about `n` objects (LCG placement).
    pub(crate) fn forest(size: f64, n: usize) -> Scene {
        let hres = 2.0;
        let hn = (size / hres) as usize;
        let mut height = vec![0.0f32; hn * hn];
        for r in 0..hn {
            for c in 0..hn {
                height[r * hn + c] = (3.0 * (c as f64 / 17.0).sin() + 2.0 * (r as f64 / 23.0).cos()) as f32;
            }
        }
        let ares = 0.5;
        let an = (size / ares) as usize;
        let mut albedo = vec![0u8; an * an * 3];
        for (k, px) in albedo.chunks_exact_mut(3).enumerate() {
            let v = ((k * 7919) % 61) as u8;
            px.copy_from_slice(&[60 + v / 2, 90 + v / 3, 40 + v / 4]);
        }
        let mut state = 12345u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let probe = Scene::new(
            RasterIn { data: &height, rows: hn, cols: hn, res: hres },
            RasterIn { data: &albedo, rows: an, cols: an, res: ares },
            &[],
            None,
            Lighting::default(),
        )
        .unwrap();
        let mut objects = Vec::with_capacity(n * 12);
        for k in 0..n {
            let (x, y) = (rnd() * size, rnd() * size);
            // Keep a trail free along y = size / 2.
            if (y - size / 2.0).abs() < 3.0 {
                continue;
            }
            let z = probe.height_at(x, y) as f32;
            let row: [f32; 12] = if k % 10 < 7 {
                let a = 1.5 + 2.0 * rnd();
                [0.0, x as f32, y as f32, z, a as f32, (2.0 + 2.0 * rnd()) as f32, (3.0 + 4.0 * rnd()) as f32, 0.18, 0.32, 0.12, (0.1 + 0.1 * rnd()) as f32, 0.7]
            } else if k % 10 < 9 {
                [1.0, x as f32, y as f32, z, 0.8, 0.6, 0.0, 0.22, 0.35, 0.15, 0.8, 0.6]
            } else {
                [1.0, x as f32, y as f32, z, 0.5, 0.35, 0.0, 0.45, 0.45, 0.43, 0.6, 0.5]
            };
            objects.extend_from_slice(&row);
        }
        Scene::new(
            RasterIn { data: &height, rows: hn, cols: hn, res: hres },
            RasterIn { data: &albedo, rows: an, cols: an, res: ares },
            &objects,
            None,
            Lighting::default(),
        )
        .unwrap()
    }

    /// A forward camera at `(x, y)`, 1.55 m above the ground, looking along +x, pitched 6° down.
    pub(crate) fn trail_camera(scene: &Scene, x: f64, y: f64) -> (Camera, usize, usize) {
        let (w, h) = (512usize, 384usize);
        let f = 0.5 * w as f64 / 40f64.to_radians().tan();
        let p = 6f64.to_radians();
        let z = scene.height_at(x, y) + 1.55;
        let fwd = [p.cos(), 0.0, -p.sin()];
        let right = [0.0, -1.0, 0.0];
        let down = [fwd[1] * right[2] - fwd[2] * right[1], fwd[2] * right[0] - fwd[0] * right[2], fwd[0] * right[1] - fwd[1] * right[0]];
        let t = [right[0], down[0], fwd[0], x, right[1], down[1], fwd[1], y, right[2], down[2], fwd[2], z, 0.0, 0.0, 0.0, 1.0];
        let k = [f, 0.0, w as f64 / 2.0 - 0.5, 0.0, f, h as f64 / 2.0 - 0.5, 0.0, 0.0, 1.0];
        (Camera::new(&t, &k).unwrap(), w, h)
    }

    /// A flat (or tilted) world without objects: `h(x, y) = a·x + b·y + c`.
    fn plane_scene(a: f64, b: f64, c: f64, objects: &[f32]) -> Scene {
        let (n, res) = (100usize, 1.0);
        let mut height = vec![0.0f32; n * n];
        for r in 0..n {
            for col in 0..n {
                let (x, y) = ((col as f64 + 0.5) * res, (n as f64 - r as f64 - 0.5) * res);
                height[r * n + col] = (a * x + b * y + c) as f32;
            }
        }
        let albedo = vec![128u8; 10 * 10 * 3];
        Scene::new(
            RasterIn { data: &height, rows: n, cols: n, res },
            RasterIn { data: &albedo, rows: 10, cols: 10, res: 10.0 },
            objects,
            None,
            Lighting::default(),
        )
        .unwrap()
    }

    /// Camera at `(x, y, z)` looking north (+y), optical x = east, y = down, pitched by `pitch`.
    fn north_camera(x: f64, y: f64, z: f64, pitch: f64, w: usize, h: usize) -> Camera {
        let (sp, cp) = (pitch.sin(), pitch.cos());
        let fwd = [0.0, cp, -sp];
        let right = [1.0, 0.0, 0.0];
        let down = [0.0, -sp, -cp];
        let t = [right[0], down[0], fwd[0], x, right[1], down[1], fwd[1], y, right[2], down[2], fwd[2], z, 0.0, 0.0, 0.0, 1.0];
        let f = 0.8 * w as f64;
        let k = [f, 0.0, (w as f64 - 1.0) / 2.0, 0.0, f, (h as f64 - 1.0) / 2.0, 0.0, 0.0, 1.0];
        Camera::new(&t, &k).unwrap()
    }

    #[test]
    fn flat_and_tilted_planes_give_the_analytic_depth() {
        for (a, b, c) in [(0.0, 0.0, 2.0), (0.03, -0.05, 1.0)] {
            let scene = plane_scene(a, b, c, &[]);
            let (w, h) = (64, 48);
            let cam = north_camera(50.0, 20.0, 5.0, 0.25, w, h);
            let (_, depth) = render_camera(&scene, &cam, w, h, 200.0).unwrap();
            let mut n_hit = 0;
            for v in 0..h {
                for u in 0..w {
                    let d = cam.ray(u as f64, v as f64);
                    let o = cam.t;
                    let t = (a * o[0] + b * o[1] + c - o[2]) / (d[2] - a * d[0] - b * d[1]);
                    let p = [o[0] + t * d[0], o[1] + t * d[1]];
                    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    let got = depth[v * w + u];
                    let inside = t > 0.0 && t * len <= 200.0 && (0.5..99.5).contains(&p[0]) && (0.5..99.5).contains(&p[1]);
                    if inside {
                        assert!((got as f64 - t).abs() < 1e-4 * t.max(1.0), "pixel ({u}, {v}): depth {got}, analytic {t}");
                        n_hit += 1;
                    } else if t <= 0.0 {
                        assert!(got.is_infinite(), "pixel ({u}, {v}) looks at the sky but has depth {got}");
                    }
                }
            }
            assert!(n_hit > w * h / 3, "only {n_hit} ground pixels");
        }
    }

    #[test]
    fn a_tree_and_a_box_appear_at_the_right_pixel_and_depth() {
        // A tree 20 m north and 5 m east of a north-facing camera at 1.5 m; a box 30 m north,
        // 6 m west. Flat ground at z = 0.
        let tree = [0.0f32, 55.0, 40.0, 0.0, 2.0, 2.0, 4.0, 0.2, 0.4, 0.2, 0.3, 0.0];
        let building = [2.0f32, 44.0, 50.0, 0.0, 2.0, 3.0, 5.0, 0.6, 0.3, 0.3, 0.0, 0.0];
        let objects: Vec<f32> = tree.iter().chain(building.iter()).copied().collect();
        let scene = plane_scene(0.0, 0.0, 0.0, &objects);
        let (w, h) = (200, 120);
        let cam = north_camera(50.0, 20.0, 1.5, 0.0, w, h);
        let (_, depth) = render_camera(&scene, &cam, w, h, 200.0).unwrap();
        let f = 0.8 * w as f64;
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        // Trunk (radius 0.3) centre column at height z = 1.5 (the image centre row): the front
        // of the trunk faces the camera at y = 40 − 0.3 (to first order).
        let u = (cx + f * 5.0 / 20.0).round() as usize;
        let v = cy.round() as usize;
        let d = depth[v * w + u] as f64;
        let dx = (u as f64 - cx) / f * d;
        let want = 20.0 - (0.09 - (dx - 5.0).powi(2)).max(0.0).sqrt();
        assert!((d - want).abs() < 1e-3, "trunk depth {d}, want {want}");
        // Left and right of the trunk the ray continues to the horizon (the ground is z = 0 and
        // the centre row is horizontal): nothing there.
        assert!(depth[v * w + u + 3].is_infinite() && depth[v * w + u - 3].is_infinite());
        // The canopy (centre z = 8, semi-axes 2) at 20 m: its lowest point z = 6 is at row
        // cy − f·4.5/20 when the ray meets it at y ≈ 40.
        let v_canopy = (cy - f * 6.5 / 20.0).round() as usize;
        let dc = depth[v_canopy * w + u] as f64;
        assert!(dc > 18.0 && dc < 20.5, "canopy depth {dc}");
        // The box's south face at y = 47, columns for x ∈ [42, 46] (6 m west): depth 27.
        for x in [42.5, 44.0, 45.5] {
            let u = (cx + f * (x - 50.0) / 27.0).round() as usize;
            let d = depth[(v + 5) * w + u] as f64;
            assert!((d - 27.0).abs() < 1e-6, "box depth {d} at column {u}");
        }
        // An object east of a north-facing camera is in the right half of the image.
        let right_cols = (w / 2..w).filter(|&u| depth[v * w + u].is_finite()).count();
        let left_cols = (0..w / 2).filter(|&u| depth[(v + 5) * w + u].is_finite()).count();
        assert!(right_cols > 0 && left_cols > 0);
    }

    #[test]
    fn ortho_is_north_up_and_shows_objects_from_above() {
        // A red-roofed box in the north-east, a tree in the south-west, grey ground.
        let building = [2.0f32, 80.0, 80.0, 0.0, 5.0, 5.0, 4.0, 0.9, 0.1, 0.1, 0.0, 0.0];
        let tree = [0.0f32, 20.0, 20.0, 0.0, 4.0, 3.0, 5.0, 0.1, 0.6, 0.1, 0.3, 0.0];
        let objects: Vec<f32> = building.iter().chain(tree.iter()).copied().collect();
        let scene = plane_scene(0.0, 0.0, 0.0, &objects);
        let img = render_ortho(&scene, 0.0, 100.0, 100, 100, 1.0).unwrap();
        let px = |r: usize, c: usize| [img[(r * 100 + c) * 3], img[(r * 100 + c) * 3 + 1], img[(r * 100 + c) * 3 + 2]];
        // Pixel (r, c) centre: x = c + 0.5, y = 100 − r − 0.5. Roof at x, y ∈ [75, 85].
        let roof = px(100 - 80, 80);
        assert!(roof[0] > 2 * roof[1] && roof[0] > 2 * roof[2], "roof {roof:?}");
        let canopy = px(100 - 20, 20);
        assert!(canopy[1] > 2 * canopy[0], "canopy {canopy:?}");
        let ground = px(50, 50);
        assert!(ground[0] == ground[1] && ground[1] == ground[2], "ground {ground:?}");
        // The roof's edges: inside at x = 75.5, outside at x = 74.5.
        assert_eq!(px(20, 75), roof);
        assert_ne!(px(20, 74), roof);
        // Out of the terrain the edge height is used, nothing is left black.
        let far = render_ortho(&scene, -50.0, 200.0, 10, 10, 1.0).unwrap();
        assert!(far.iter().all(|&v| v > 0));
    }

    #[test]
    fn bad_camera_and_sizes_are_rejected() {
        let scene = plane_scene(0.0, 0.0, 0.0, &[]);
        let mut t = [0.0f64; 16];
        t[0] = 1.0;
        t[5] = 1.0;
        t[10] = 1.0;
        t[15] = 1.0;
        let k = [100.0, 0.0, 10.0, 0.0, 100.0, 10.0, 0.0, 0.0, 1.0];
        assert!(Camera::new(&t, &k).is_ok());
        let mut bad = t;
        bad[0] = 2.0;
        assert!(Camera::new(&bad, &k).unwrap_err().to_string().starts_with("T_world_cam"));
        let mut bad_k = k;
        bad_k[0] = 0.0;
        assert!(Camera::new(&t, &bad_k).unwrap_err().to_string().starts_with("K"));
        let cam = Camera::new(&t, &k).unwrap();
        assert!(render_camera(&scene, &cam, 0, 10, 80.0).is_err());
        assert!(render_camera(&scene, &cam, 10, 10, -1.0).is_err());
        assert!(render_ortho(&scene, 0.0, 0.0, 10, 10, 0.0).unwrap_err().to_string().starts_with("resolution"));
    }

    #[test]
    #[ignore = "timing: cargo test --release render_timing -- --ignored --nocapture"]
    fn render_timing() {
        let t0 = std::time::Instant::now();
        let scene = forest(1000.0, 30_000);
        println!("build {:.3} s, {} objects, bin {:.1} m", t0.elapsed().as_secs_f64(), scene.objects.len(), scene.bins.cell);
        let mut total = 0.0;
        let frames: usize = std::env::var("BEVLOC_TIMING_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
        for (k, x) in [100.0, 300.0, 500.0, 700.0, 900.0].iter().take(frames).enumerate() {
            let (cam, w, h) = trail_camera(&scene, *x, 500.0 + k as f64 * 0.3);
            let t = std::time::Instant::now();
            let (_rgb, _d) = render_camera(&scene, &cam, w, h, 80.0).unwrap();
            total += t.elapsed().as_secs_f64();
        }
        println!("camera 512x384: {:.1} ms/frame ({} threads)", total / frames as f64 * 1e3, crate::parallel::num_threads());
        if std::env::var("BEVLOC_TIMING_ORTHO").is_ok_and(|v| v == "0") {
            return;
        }
        let t = std::time::Instant::now();
        let _ = render_ortho(&scene, 0.0, 1000.0, 1000, 1000, 0.3).unwrap();
        println!("ortho 1000x1000 @0.3 m: {:.3} s", t.elapsed().as_secs_f64());
    }
}
