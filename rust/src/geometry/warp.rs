//! SE(2) warping of BEVs with bilinear sampling, and the temporal stack (the paper's `BEV_G`).
//!
//! `warp(bev, T_src_dst)`: `out[c, i, j]` samples `bev[c]` at the source-frame point
//! `T_src_dst · p_dst(i, j)`, `p_dst(i, j) = (x0 + (i + ½)·vx, y0 + (j + ½)·vy)` (cell centres).
//! The continuous index of a point `p` is `fi = (p.x − x0)/vx − ½`, `fj = (p.y − y0)/vy − ½`;
//! neighbours outside the array contribute 0. This equals torch
//! `grid_sample(padding_mode="zeros", align_corners=False)` with the matching grid.
//!
//! The taps (four neighbour offsets and weights per output cell) depend only on the pose, so
//! they are computed once per frame and applied to every channel, sixteen channels at a time.

use rayon::prelude::*;

use super::se::{relative_poses, Se2};
use crate::error::{BevlocError, Result};

/// Channels per parallel task: each tap is loaded once per block.
const BLOCK: usize = 16;
/// Block size for the channels left over after the full blocks (then one at a time).
const SMALL_BLOCK: usize = 4;

/// The planar part of a grid: cell size `(vx, vy)` and origin `(x0, y0)`, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneGrid {
    pub voxel_xy: [f64; 2],
    pub origin_xy: [f64; 2],
}

impl PlaneGrid {
    pub fn new(voxel_xy: [f64; 2], origin_xy: [f64; 2]) -> Result<Self> {
        if !voxel_xy.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(BevlocError::value("voxel_xy", format!("every value must be finite and > 0, got {voxel_xy:?}")));
        }
        if !origin_xy.iter().all(|o| o.is_finite()) {
            return Err(BevlocError::value("origin_xy", format!("every value must be finite, got {origin_xy:?}")));
        }
        Ok(Self { voxel_xy, origin_xy })
    }
}

/// A stack of `count` BEVs `(C, X, Y)`, row-major and contiguous.
#[derive(Debug, Clone, Copy)]
pub struct BevStack<'a> {
    pub data: &'a [f32],
    pub count: usize,
    pub channels: usize,
    pub nx: usize,
    pub ny: usize,
}

impl<'a> BevStack<'a> {
    /// Validate: every extent >= 1 (an empty BEV is an `Empty` error), `data` of matching length.
    pub fn new(data: &'a [f32], count: usize, channels: usize, nx: usize, ny: usize, name: &str) -> Result<Self> {
        if count == 0 || channels == 0 || nx == 0 || ny == 0 {
            return Err(BevlocError::empty(name));
        }
        if data.len() != count * channels * nx * ny {
            return Err(BevlocError::shape(name, format!("{} values", count * channels * nx * ny), data.len().to_string()));
        }
        Ok(Self { data, count, channels, nx, ny })
    }

    fn plane(&self) -> usize {
        self.nx * self.ny
    }
}

/// An output cell whose four neighbours are all inside: `base` is the top-left neighbour.
#[derive(Debug, Clone, Copy)]
struct Inner {
    out: u32,
    base: u32,
    w: [f32; 4],
}

/// A border cell: up to four in-bounds neighbours (`n` of them).
#[derive(Debug, Clone, Copy)]
struct Border {
    out: u32,
    n: u32,
    idx: [u32; 4],
    w: [f32; 4],
}

/// Bilinear taps of one warp on an `nx × ny` plane. Invariant (established by [`taps`]):
/// every `out < plane`, every inner `base + ny + 1 < plane`, every border `idx[..n] < plane`.
struct Taps {
    inner: Vec<Inner>,
    border: Vec<Border>,
    /// The pose is exactly the identity: the warp is a copy.
    identity: bool,
    plane: usize,
}

/// `floor(x)` for finite `|x| < 2^62` without the libm call (baseline x86-64 has no `roundsd`).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

fn taps(t: &Se2, grid: &PlaneGrid, nx: usize, ny: usize) -> Taps {
    let identity = t.x == 0.0 && t.y == 0.0 && t.yaw == 0.0;
    let plane = nx * ny;
    let mut inner = Vec::new();
    let mut border = Vec::new();
    if identity {
        return Taps { inner, border, identity, plane };
    }
    let [vx, vy] = grid.voxel_xy;
    let [x0, y0] = grid.origin_xy;
    let (s, c) = t.yaw.sin_cos();
    inner.reserve(plane);
    for i in 0..nx {
        let px = x0 + (i as f64 + 0.5) * vx;
        for j in 0..ny {
            let py = y0 + (j as f64 + 0.5) * vy;
            let sx = t.x + c * px - s * py;
            let sy = t.y + s * px + c * py;
            let fi = (sx - x0) / vx - 0.5;
            let fj = (sy - y0) / vy - 0.5;
            // Also rejects NaN; far-away cells have no neighbour inside.
            if !(fi > -1.0 && fi < nx as f64 && fj > -1.0 && fj < ny as f64) {
                continue;
            }
            let (i0, j0) = (floor_i64(fi), floor_i64(fj));
            let (a, b) = (fi - i0 as f64, fj - j0 as f64);
            let w = [((1.0 - a) * (1.0 - b)) as f32, ((1.0 - a) * b) as f32, (a * (1.0 - b)) as f32, (a * b) as f32];
            let out = (i * ny + j) as u32;
            if i0 >= 0 && j0 >= 0 && i0 + 1 < nx as i64 && j0 + 1 < ny as i64 {
                inner.push(Inner { out, base: (i0 as usize * ny + j0 as usize) as u32, w });
            } else {
                let mut cell = Border { out, n: 0, idx: [0; 4], w: [0.0; 4] };
                for (k, (di, dj)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                    let (ii, jj) = (i0 + di, j0 + dj);
                    if ii >= 0 && jj >= 0 && ii < nx as i64 && jj < ny as i64 {
                        cell.idx[cell.n as usize] = (ii as usize * ny + jj as usize) as u32;
                        cell.w[cell.n as usize] = w[k];
                        cell.n += 1;
                    }
                }
                border.push(cell);
            }
        }
    }
    Taps { inner, border, identity, plane }
}

/// Warp `B` consecutive planes of `src` into `dst` (both `B × plane`, `dst` zeroed).
fn apply<const B: usize>(taps: &Taps, ny: usize, src: &[f32], dst: &mut [f32]) {
    let plane = taps.plane;
    assert!(src.len() == B * plane && dst.len() == B * plane, "warp: plane buffers do not match the taps");
    if taps.identity {
        dst.copy_from_slice(src);
        return;
    }
    for t in &taps.inner {
        let (o, b) = (t.out as usize, t.base as usize);
        for k in 0..B {
            let (s, d) = (k * plane + b, k * plane + o);
            // SAFETY: `Taps` invariant: `o < plane` and `b + ny + 1 < plane`, and both buffers
            // hold `B` planes (asserted above), so every index is in bounds.
            unsafe {
                *dst.get_unchecked_mut(d) = t.w[0] * *src.get_unchecked(s)
                    + t.w[1] * *src.get_unchecked(s + 1)
                    + t.w[2] * *src.get_unchecked(s + ny)
                    + t.w[3] * *src.get_unchecked(s + ny + 1);
            }
        }
    }
    for t in &taps.border {
        for k in 0..B {
            let s = &src[k * plane..(k + 1) * plane];
            let mut v = 0.0f32;
            for q in 0..t.n as usize {
                v += t.w[q] * s[t.idx[q] as usize];
            }
            dst[k * plane + t.out as usize] = v;
        }
    }
}

/// Warp every frame `k` of `stack` with `poses[k]` into `out` (same layout), in parallel over
/// (frame, block of channels).
fn warp_frames(stack: &BevStack, poses: &[Se2], grid: &PlaneGrid, kernel: &str) -> Result<Vec<f32>> {
    let plane = stack.plane();
    let (nx, ny, c) = (stack.nx, stack.ny, stack.channels);
    if (nx * ny) as u64 > u32::MAX as u64 {
        return Err(BevlocError::value("bev", format!("at most {} cells per BEV, got {}", u32::MAX, nx * ny)));
    }
    let mut out = vec![0f32; stack.data.len()];
    crate::parallel::install(kernel, || {
        let taps: Vec<Taps> = poses.par_iter().map(|p| taps(p, grid, nx, ny)).collect();
        let mut tasks = Vec::new();
        let mut rest: &mut [f32] = &mut out;
        for k in 0..stack.count {
            let mut c0 = 0;
            while c0 < c {
                let b = if c - c0 >= BLOCK { BLOCK } else if c - c0 >= SMALL_BLOCK { SMALL_BLOCK } else { 1 };
                let (head, tail) = rest.split_at_mut(b * plane);
                tasks.push((k, c0, b, head));
                rest = tail;
                c0 += b;
            }
        }
        tasks.into_par_iter().for_each(|(k, c0, b, dst)| {
            let src = &stack.data[(k * c + c0) * plane..(k * c + c0 + b) * plane];
            if b == BLOCK {
                apply::<BLOCK>(&taps[k], ny, src, dst);
            } else if b == SMALL_BLOCK {
                apply::<SMALL_BLOCK>(&taps[k], ny, src, dst);
            } else {
                apply::<1>(&taps[k], ny, src, dst);
            }
        });
        Ok(())
    })?;
    Ok(out)
}

/// Warp one BEV `(C, X, Y)` by `T_src_dst` (the destination frame's pose in the source frame).
pub fn warp_bev(bev: &BevStack, t_src_dst: [f64; 3], grid: &PlaneGrid) -> Result<Vec<f32>> {
    if bev.count != 1 {
        return Err(BevlocError::shape("bev", "one BEV (C, X, Y)", format!("{} BEVs", bev.count)));
    }
    let t = Se2::from_array(t_src_dst, "T_src_dst")?;
    warp_frames(bev, &[t], grid, "warp_bev")
}

/// Warp each of `B` BEVs into the frame of the last pose and stack them channel-wise:
/// `(B, C, X, Y)` -> `(B·C, X, Y)`, frame 0 first. `poses[k] = T_odom_base_k = [x, y, yaw]`.
pub fn temporal_stack(bevs: &BevStack, poses: &[[f64; 3]], grid: &PlaneGrid) -> Result<Vec<f32>> {
    if poses.len() != bevs.count {
        return Err(BevlocError::shape("poses", format!("({}, 3) (one per BEV)", bevs.count), format!("({}, 3)", poses.len())));
    }
    let rel = relative_poses(poses)?;
    let rel: Vec<Se2> = rel.into_iter().map(|p| Se2 { x: p[0], y: p[1], yaw: p[2] }).collect();
    warp_frames(bevs, &rel, grid, "temporal_stack")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn grid(n: usize) -> PlaneGrid {
        // Unit cells centred on the robot.
        PlaneGrid::new([1.0, 1.0], [-(n as f64) / 2.0, -(n as f64) / 2.0]).unwrap()
    }

    #[test]
    fn a_quarter_turn_rotates_the_array() {
        // 4 x 4, cell (i, j) = 10 i + j. T_src_dst = yaw +90°: the destination cell at p samples
        // the source at R p, i.e. (x, y) -> (-y, x): out[i, j] = bev[3 - j, i].
        let n = 4;
        let bev: Vec<f32> = (0..n * n).map(|q| (10 * (q / n) + q % n) as f32).collect();
        let s = BevStack::new(&bev, 1, 1, n, n, "bev").unwrap();
        let out = warp_bev(&s, [0.0, 0.0, FRAC_PI_2], &grid(n)).unwrap();
        for i in 0..n {
            for j in 0..n {
                assert!((out[i * n + j] - bev[(n - 1 - j) * n + i]).abs() < 1e-5, "({i}, {j})");
            }
        }
    }

    #[test]
    fn a_half_cell_shift_averages_and_pads_with_zero() {
        // 1 x 3 along y: shifting by +0.5 cell samples between neighbours; the last cell reads
        // half outside -> half its value.
        let bev = [2.0f32, 4.0, 8.0];
        let s = BevStack::new(&bev, 1, 1, 1, 3, "bev").unwrap();
        let g = PlaneGrid::new([1.0, 1.0], [-0.5, -1.5]).unwrap();
        let out = warp_bev(&s, [0.0, 0.5, 0.0], &g).unwrap();
        // Along x the single row is sampled at fi = 0 exactly.
        assert_eq!(out, vec![3.0, 6.0, 4.0]);
        let gone = warp_bev(&s, [0.0, 10.0, 0.0], &g).unwrap();
        assert_eq!(gone, vec![0.0; 3]);
    }

    #[test]
    fn identity_copies_and_channels_are_independent() {
        let (c, n) = (22, 5); // a block of 16, one of 4, two single channels
        let bev: Vec<f32> = (0..c * n * n).map(|q| q as f32).collect();
        let s = BevStack::new(&bev, 1, c, n, n, "bev").unwrap();
        assert_eq!(warp_bev(&s, [0.0; 3], &grid(n)).unwrap(), bev);
        // An integer shift of one cell along x: out[c, i, j] = bev[c, i + 1, j], last row 0.
        let out = warp_bev(&s, [1.0, 0.0, 0.0], &grid(n)).unwrap();
        for ch in 0..c {
            for i in 0..n {
                for j in 0..n {
                    let want = if i + 1 < n { bev[(ch * n + i + 1) * n + j] } else { 0.0 };
                    assert!((out[(ch * n + i) * n + j] - want).abs() < 1e-4);
                }
            }
        }
    }

    #[test]
    fn temporal_stack_puts_the_reference_last_unchanged() {
        let (b, c, n) = (3, 5, 6);
        let bevs: Vec<f32> = (0..b * c * n * n).map(|q| (q % 17) as f32).collect();
        let s = BevStack::new(&bevs, b, c, n, n, "bevs").unwrap();
        let poses = [[1.0, 2.0, 0.0], [1.5, 2.0, 0.0], [2.0, 2.0, 0.0]];
        let out = temporal_stack(&s, &poses, &grid(n)).unwrap();
        let plane = n * n;
        assert_eq!(&out[2 * c * plane..], &bevs[2 * c * plane..]);
        // Frame 1 is 0.5 m behind the reference along its heading: equals warp_bev with that pose.
        let one = BevStack::new(&bevs[c * plane..2 * c * plane], 1, c, n, n, "bev").unwrap();
        let w = warp_bev(&one, [0.5, 0.0, 0.0], &grid(n)).unwrap();
        for (a, e) in out[c * plane..2 * c * plane].iter().zip(&w) {
            assert!((a - e).abs() < 1e-5);
        }
        assert!(matches!(temporal_stack(&s, &poses[..2], &grid(n)), Err(BevlocError::Shape { .. })));
        assert!(matches!(BevStack::new(&[], 0, 1, 1, 1, "bevs"), Err(BevlocError::Empty { .. })));
        assert!(matches!(warp_bev(&one, [f64::NAN, 0.0, 0.0], &grid(n)), Err(BevlocError::Value { .. })));
    }
}
