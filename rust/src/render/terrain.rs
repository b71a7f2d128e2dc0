//! The terrain heightfield and its ray intersection.
//!
//! The surface is the bilinear interpolant of the height samples (clamped beyond the outermost
//! sample centres), so a planar raster is reproduced exactly. To march rays fast the cells between
//! sample centres carry a max-pyramid: level 0 holds each cell's highest corner (a bilinear patch
//! never exceeds its corners), level `k` the max of 2×2 nodes of level `k−1`. A ray descends the
//! pyramid where it could touch the surface and skips whole nodes where it passes above them;
//! in a level-0 cell the ray/bilinear-patch intersection is solved exactly (a quadratic in t).

use super::noise::ffloor;
use super::scene::Raster;

/// Heightfield with a max-pyramid. Grid coordinates: padded sample `(i, j)` sits at world
/// `x = (i − 0.5)·res`, `y = (j − 0.5)·res` (one duplicated edge sample on each side), so cell
/// `(ci, cj)` spans `gx ∈ [ci, ci + 1]`, `gy ∈ [cj, cj + 1]` with `gx = x/res + 0.5`.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// Padded samples, `(rows + 2) × (cols + 2)`, south-up.
    h: Vec<f32>,
    /// Padded sample counts.
    pw: usize,
    ph: usize,
    pub res: f64,
    /// `levels[k]` is `(nx, ny, max)` of pyramid level `k` (level 0 = cells).
    levels: Vec<(usize, usize, Vec<f32>)>,
    /// Global height range, m.
    pub h_min: f64,
    pub h_max: f64,
}

/// Pyramid level of the blocks the march skips (blocks of 8 × 8 cells).
const BLOCK_LEVEL: usize = 3;

/// A terrain hit: ray parameter and the (unit) surface normal.
#[derive(Debug, Clone, Copy)]
pub struct TerrainHit {
    pub t: f64,
    pub normal: [f64; 3],
}

impl Terrain {
    /// Build from a south-up raster of heights (finite values, checked by the caller).
    pub fn new(r: &Raster<f32, 1>) -> Self {
        let (pw, ph) = (r.cols + 2, r.rows + 2);
        let mut h = vec![0.0f32; pw * ph];
        for j in 0..ph {
            for i in 0..pw {
                h[j * pw + i] = r.at(i as isize - 1, j as isize - 1, 0);
            }
        }
        let (nx0, ny0) = (pw - 1, ph - 1);
        let mut base = vec![0.0f32; nx0 * ny0];
        for j in 0..ny0 {
            for i in 0..nx0 {
                let a = h[j * pw + i].max(h[j * pw + i + 1]);
                let b = h[(j + 1) * pw + i].max(h[(j + 1) * pw + i + 1]);
                base[j * nx0 + i] = a.max(b);
            }
        }
        let mut levels = vec![(nx0, ny0, base)];
        while {
            let (nx, ny, _) = &levels[levels.len() - 1];
            *nx > 1 || *ny > 1
        } {
            let (nx, ny, prev) = &levels[levels.len() - 1];
            let (nx2, ny2) = ((nx + 1) / 2, (ny + 1) / 2);
            let mut next = vec![f32::NEG_INFINITY; nx2 * ny2];
            for j in 0..*ny {
                for i in 0..*nx {
                    let k = (j / 2) * nx2 + i / 2;
                    next[k] = next[k].max(prev[j * nx + i]);
                }
            }
            levels.push((nx2, ny2, next));
        }
        let h_min = h.iter().copied().fold(f32::INFINITY, f32::min) as f64;
        let h_max = h.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        Self { h, pw, ph, res: r.res, levels, h_min, h_max }
    }

    #[inline]
    fn sample(&self, i: usize, j: usize) -> f64 {
        self.h[j * self.pw + i] as f64
    }

    /// World extent of the height raster `(width, height)`, m.
    pub fn extent(&self) -> (f64, f64) {
        ((self.pw - 2) as f64 * self.res, (self.ph - 2) as f64 * self.res)
    }

    /// Bilinear height and its gradient `(dh/dx, dh/dy)` at world `(x, y)`.
    pub fn height_grad(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        let gx = (x / self.res + 0.5).clamp(0.0, (self.pw - 1) as f64);
        let gy = (y / self.res + 0.5).clamp(0.0, (self.ph - 1) as f64);
        let ci = (ffloor(gx) as usize).min(self.pw - 2);
        let cj = (ffloor(gy) as usize).min(self.ph - 2);
        let (u, v) = (gx - ci as f64, gy - cj as f64);
        let (a, b, c, d) = self.patch(ci, cj);
        let h = a + b * u + c * v + d * u * v;
        (h, [(b + d * v) / self.res, (c + d * u) / self.res])
    }

    /// Bilinear height at world `(x, y)`.
    #[inline]
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        self.height_grad(x, y).0
    }

    /// Coefficients of cell `(ci, cj)`: `h(u, v) = A + B·u + C·v + D·u·v`, `u, v ∈ [0, 1]`.
    #[inline]
    fn patch(&self, ci: usize, cj: usize) -> (f64, f64, f64, f64) {
        let h00 = self.sample(ci, cj);
        let h10 = self.sample(ci + 1, cj);
        let h01 = self.sample(ci, cj + 1);
        let h11 = self.sample(ci + 1, cj + 1);
        (h00, h10 - h00, h01 - h00, h00 - h10 - h01 + h11)
    }

    /// Unit upward normal from a height gradient.
    #[inline]
    pub fn normal_from_grad(g: [f64; 2]) -> [f64; 3] {
        let n = (g[0] * g[0] + g[1] * g[1] + 1.0).sqrt();
        [-g[0] / n, -g[1] / n, 1.0 / n]
    }

    /// First intersection of the ray `o + t·d` with the surface for `t ∈ [t0, t1]`.
    /// A ray that starts below the surface hits at `t0`.
    pub fn intersect(&self, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64) -> Option<TerrainHit> {
        let (mut t0, mut t1) = (t0, t1);
        // Vertical slab: nothing above the highest sample.
        if d[2] >= 0.0 && o[2] + t0 * d[2] > self.h_max {
            return None;
        }
        if d[2] > 0.0 {
            t1 = t1.min((self.h_max - o[2]) / d[2]);
        } else if d[2] < 0.0 {
            t0 = t0.max((self.h_max - o[2]) / d[2]);
        }
        // Horizontal slabs of the grid, in grid coordinates.
        let go = [o[0] / self.res + 0.5, o[1] / self.res + 0.5];
        let gd = [d[0] / self.res, d[1] / self.res];
        let ext = [(self.pw - 1) as f64, (self.ph - 1) as f64];
        for k in 0..2 {
            if gd[k] == 0.0 {
                if go[k] < 0.0 || go[k] > ext[k] {
                    return None;
                }
            } else {
                let ta = (0.0 - go[k]) / gd[k];
                let tb = (ext[k] - go[k]) / gd[k];
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if !(t0 <= t1) {
            return None;
        }
        if gd[0] == 0.0 && gd[1] == 0.0 {
            return self.vertical(o, d, t0, t1);
        }
        // Coarse-to-fine: walk blocks of 2^LB × 2^LB cells (pyramid level LB) and skip those the
        // ray passes above; inside a block, walk its cells with an incremental 2-D DDA, skip
        // cells by their max and solve the patch exactly where the ray can touch it.
        let lb = BLOCK_LEVEL.min(self.levels.len() - 1);
        let (bnx, bny, ref bmax) = self.levels[lb];
        let bsize = (1usize << lb) as f64;
        let inv_b = 1.0 / bsize;
        let (cnx, cny, ref cmax) = self.levels[0];
        let inv = [if gd[0] != 0.0 { 1.0 / gd[0] } else { f64::INFINITY }, if gd[1] != 0.0 { 1.0 / gd[1] } else { f64::INFINITY }];
        let step = [if gd[0] > 0.0 { 1isize } else { -1 }, if gd[1] > 0.0 { 1isize } else { -1 }];
        let dt_cell = [inv[0].abs(), inv[1].abs()];
        let z_at = |t: f64| o[2] + t * d[2];
        let exit = |g0: f64, inv: f64, gdk: f64, idx: usize, size: f64| -> f64 {
            if gdk > 0.0 {
                ((idx + 1) as f64 * size - g0) * inv
            } else if gdk < 0.0 {
                (idx as f64 * size - g0) * inv
            } else {
                f64::INFINITY
            }
        };
        let eps = 1e-9 * (1.0 + t1.abs());
        let mut t = t0;
        for _ in 0..1_000_000 {
            if t > t1 {
                return None;
            }
            let px = go[0] + t * gd[0];
            let py = go[1] + t * gd[1];
            let bi = (ffloor(px * inv_b).max(0.0) as usize).min(bnx - 1);
            let bj = (ffloor(py * inv_b).max(0.0) as usize).min(bny - 1);
            let t_bexit = exit(go[0], inv[0], gd[0], bi, bsize).min(exit(go[1], inv[1], gd[1], bj, bsize)).min(t1).max(t);
            if z_at(t).min(z_at(t_bexit)) > bmax[bj * bnx + bi] as f64 {
                t = t_bexit + eps;
                continue;
            }
            // Cells of this block.
            let mut ci = (ffloor(px).max(0.0) as usize).min(cnx - 1);
            let mut cj = (ffloor(py).max(0.0) as usize).min(cny - 1);
            let mut tx = exit(go[0], inv[0], gd[0], ci, 1.0);
            let mut ty = exit(go[1], inv[1], gd[1], cj, 1.0);
            let mut tc = t;
            loop {
                let t_cexit = tx.min(ty).min(t_bexit).max(tc);
                if z_at(tc).min(z_at(t_cexit)) <= cmax[cj * cnx + ci] as f64 {
                    if let Some(hit) = self.cell_hit(ci, cj, o, d, go, gd, tc, t_cexit) {
                        return Some(hit);
                    }
                }
                if t_cexit >= t_bexit {
                    break;
                }
                tc = t_cexit;
                if tx < ty {
                    let n = ci as isize + step[0];
                    if n < 0 || n as usize >= cnx {
                        return None;
                    }
                    ci = n as usize;
                    tx += dt_cell[0];
                } else {
                    let n = cj as isize + step[1];
                    if n < 0 || n as usize >= cny {
                        return None;
                    }
                    cj = n as usize;
                    ty += dt_cell[1];
                }
            }
            t = t_bexit + eps;
        }
        None
    }

    /// A vertical ray (`d = (0, 0, dz)`): compare with the height below the origin.
    fn vertical(&self, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64) -> Option<TerrainHit> {
        let (h, g) = self.height_grad(o[0], o[1]);
        let z0 = o[2] + t0 * d[2];
        let normal = Self::normal_from_grad(g);
        if z0 <= h {
            return Some(TerrainHit { t: t0, normal });
        }
        if d[2] < 0.0 {
            let t = (h - o[2]) / d[2];
            if t <= t1 {
                return Some(TerrainHit { t, normal });
            }
        }
        None
    }

    /// Exact ray / bilinear-patch intersection inside cell `(ci, cj)` for `t ∈ [ta, tb]`.
    #[allow(clippy::too_many_arguments)]
    fn cell_hit(&self, ci: usize, cj: usize, o: [f64; 3], d: [f64; 3], go: [f64; 2], gd: [f64; 2], ta: f64, tb: f64) -> Option<TerrainHit> {
        let (a, b, c, dd) = self.patch(ci, cj);
        // Local coordinates at ta, and their rates.
        let ua = go[0] + ta * gd[0] - ci as f64;
        let va = go[1] + ta * gd[1] - cj as f64;
        let za = o[2] + ta * d[2];
        let (du, dv, dz) = (gd[0], gd[1], d[2]);
        // f(s) = z(s) − h(s) = q2·s² + q1·s + q0, s = t − ta.
        let q0 = za - (a + b * ua + c * va + dd * ua * va);
        let q1 = dz - b * du - c * dv - dd * (ua * dv + va * du);
        let q2 = -dd * du * dv;
        let len = tb - ta;
        let s = if q0 <= 0.0 {
            Some(0.0)
        } else {
            smallest_root(q2, q1, q0, len)
        }?;
        let t = ta + s;
        let u = (ua + s * du).clamp(0.0, 1.0);
        let v = (va + s * dv).clamp(0.0, 1.0);
        let g = [(b + dd * v) / self.res, (c + dd * u) / self.res];
        Some(TerrainHit { t, normal: Self::normal_from_grad(g) })
    }
}

/// Smallest root of `q2·s² + q1·s + q0` in `[0, len]`, given `q0 > 0`.
fn smallest_root(q2: f64, q1: f64, q0: f64, len: f64) -> Option<f64> {
    let scale = q1.abs().max(q0.abs()).max(1e-300);
    if q2.abs() <= 1e-12 * scale {
        if q1 < 0.0 {
            let s = -q0 / q1;
            return (s <= len).then_some(s);
        }
        return None;
    }
    let disc = q1 * q1 - 4.0 * q2 * q0;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    // Numerically stable pair of roots.
    let qq = -0.5 * (q1 + q1.signum() * sq);
    let r1 = qq / q2;
    let r2 = if qq != 0.0 { q0 / qq } else { r1 };
    let (lo, hi) = if r1 < r2 { (r1, r2) } else { (r2, r1) };
    if (0.0..=len).contains(&lo) {
        Some(lo)
    } else if (0.0..=len).contains(&hi) {
        Some(hi)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(rows: usize, cols: usize, res: f64, f: impl Fn(f64, f64) -> f64) -> Terrain {
        // North-up input: row r at y = (rows − r − 0.5)·res.
        let mut data = vec![0.0f32; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let x = (c as f64 + 0.5) * res;
                let y = (rows as f64 - r as f64 - 0.5) * res;
                data[r * cols + c] = f(x, y) as f32;
            }
        }
        Terrain::new(&Raster::<f32, 1>::from_north_up(&data, rows, cols, res))
    }

    #[test]
    fn height_at_reproduces_a_tilted_plane() {
        let f = |x: f64, y: f64| 0.05 * x - 0.02 * y + 3.0;
        let t = plane(40, 50, 2.0, f);
        for k in 0..100 {
            let x = 1.0 + (k as f64 * 0.97) % 98.0;
            let y = 1.0 + (k as f64 * 1.31) % 78.0;
            assert!((t.height_at(x, y) - f(x, y)).abs() < 1e-4, "{x} {y}");
        }
        let (_, g) = t.height_grad(30.0, 30.0);
        assert!((g[0] - 0.05).abs() < 1e-5 && (g[1] + 0.02).abs() < 1e-5);
    }

    #[test]
    fn rays_hit_a_tilted_plane_where_analytic() {
        let (a, b, c) = (0.04, -0.03, 2.0);
        let t = plane(64, 64, 1.5, |x, y| a * x + b * y + c);
        let o = [20.0, 30.0, 6.0];
        let mut hits = 0;
        for k in 0..400 {
            let az = k as f64 * 0.0157 * 4.0;
            let el = -0.05 - (k % 20) as f64 * 0.04;
            let d = [az.cos() * el.cos(), az.sin() * el.cos(), el.sin()];
            let want = (a * o[0] + b * o[1] + c - o[2]) / (d[2] - a * d[0] - b * d[1]);
            let px = o[0] + want * d[0];
            let py = o[1] + want * d[1];
            let inside = (1.0..94.0).contains(&px) && (1.0..94.0).contains(&py);
            match t.intersect(o, d, 0.0, 500.0) {
                Some(h) => {
                    assert!(inside, "hit outside the raster at {px} {py}");
                    assert!((h.t - want).abs() < 1e-6 * want.max(1.0), "t {} want {}", h.t, want);
                    let n = [-a, -b, 1.0];
                    let nn = (a * a + b * b + 1.0f64).sqrt();
                    for i in 0..3 {
                        assert!((h.normal[i] - n[i] / nn).abs() < 1e-6);
                    }
                    hits += 1;
                }
                None => assert!(!inside, "missed at {px} {py}"),
            }
        }
        assert!(hits > 200);
        // Upward rays and rays leaving the raster miss.
        assert!(t.intersect(o, [0.0, 0.6, 0.8], 0.0, 1e4).is_none());
        // A vertical ray.
        let h = t.intersect([10.0, 10.0, 50.0], [0.0, 0.0, -1.0], 0.0, 1e3).unwrap();
        assert!((h.t - (50.0 - (a * 10.0 + b * 10.0 + c))).abs() < 1e-5);
    }

    #[test]
    fn rays_find_a_narrow_ridge() {
        // A single raised sample in a flat field must not be skipped by the pyramid.
        let mut data = vec![0.0f32; 128 * 128];
        data[60 * 128 + 70] = 5.0;
        let t = Terrain::new(&Raster::<f32, 1>::from_north_up(&data, 128, 128, 1.0));
        // The spike's sample is at x = 70.5, y = 128 − 60 − 0.5 = 67.5.
        let o = [10.0, 67.5, 2.0];
        let h = t.intersect(o, [1.0, 0.0, 0.0], 0.0, 1e3).expect("ridge hit");
        // The bilinear tent reaches z = 2 at 0.6 cells before the peak.
        assert!((h.t - (70.5 - 0.6 - 10.0)).abs() < 1e-9, "{}", h.t);
        assert!(h.normal[0] < 0.0);
    }
}
