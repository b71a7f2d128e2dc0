//! SE(2) warping of BEVs with bilinear sampling, and the temporal stack (the paper's `BEV_G`).
//!
//! `warp(bev, T_src_dst)`: `out[c, i, j]` samples `bev[c]` at the source-frame point
//! `T_src_dst · p_dst(i, j)`, `p_dst(i, j) = (x0 + (i + ½)·vx, y0 + (j + ½)·vy)` (cell centres).
//! The continuous index of a point `p` is `fi = (p.x − x0)/vx − ½`, `fj = (p.y − y0)/vy − ½`;
//! neighbours outside the array contribute 0. This equals torch
//! `grid_sample(padding_mode="zeros", align_corners=False)` with the matching grid.
//!
//! The taps (four neighbour offsets and weights per output cell, module `taps`) depend only
//! on the pose, so they are computed once per frame and applied to every channel, one plane at
//! a time; frames and blocks of channels run in parallel. The output is written once, never
//! zeroed first.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::se::{relative_poses, Se2};
use super::taps::{apply, taps};
use crate::error::{BevlocError, Result};

/// Channels per parallel task (warped one plane at a time).
const BLOCK: usize = 16;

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

/// Warp every frame `k` of `stack` with `poses[k]` into `out` (same layout, every element
/// written), in parallel over frames and, within a frame, over blocks of channels.
fn warp_frames_into(stack: &BevStack, poses: &[Se2], grid: &PlaneGrid, kernel: &str, out: &mut [MaybeUninit<f32>]) -> Result<()> {
    let plane = stack.plane();
    let (nx, ny, c) = (stack.nx, stack.ny, stack.channels);
    if (nx * ny) as u64 > u32::MAX as u64 {
        return Err(BevlocError::value("bev", format!("at most {} cells per BEV, got {}", u32::MAX, nx * ny)));
    }
    if poses.len() != stack.count {
        return Err(BevlocError::shape("poses", format!("{} poses (one per BEV)", stack.count), poses.len().to_string()));
    }
    if out.len() != stack.data.len() {
        return Err(BevlocError::shape("out", format!("{} values (as the input)", stack.data.len()), out.len().to_string()));
    }
    crate::parallel::install(kernel, || {
        out.par_chunks_mut(c * plane).zip(stack.data.par_chunks(c * plane)).zip(poses).for_each(|((dst, src), pose)| {
            let taps = taps(pose, grid, nx, ny);
            dst.par_chunks_mut(BLOCK * plane).zip(src.par_chunks(BLOCK * plane)).for_each(|(dst, src)| {
                for (k, d) in dst.chunks_exact_mut(plane).enumerate() {
                    apply(&taps, &src[k * plane..(k + 1) * plane], d, src.get((k + 1) * plane..(k + 2) * plane));
                }
            });
        });
        Ok(())
    })
}

/// [`warp_frames_into`] a new vector.
fn warp_frames(stack: &BevStack, poses: &[Se2], grid: &PlaneGrid, kernel: &str) -> Result<Vec<f32>> {
    let n = stack.data.len();
    let mut out: Vec<f32> = Vec::with_capacity(n);
    // Not zeroed first: `apply` writes every cell of its plane, and the planes tile `out`.
    warp_frames_into(stack, poses, grid, kernel, &mut out.spare_capacity_mut()[..n])?;
    // SAFETY: the capacity is `n`, and `warp_frames_into` returned Ok, so it wrote all `n`
    // cells (see `apply`); on an error or a panic (an error from `install`) `out` is dropped empty.
    unsafe { out.set_len(n) };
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
    warp_frames(bevs, &stack_poses(bevs, poses)?, grid, "temporal_stack")
}

/// [`temporal_stack`] into `out` (`B·C·X·Y` values, overwritten), for a caller that keeps one
/// output buffer between calls instead of a new allocation each time.
pub fn temporal_stack_into(bevs: &BevStack, poses: &[[f64; 3]], grid: &PlaneGrid, out: &mut [f32]) -> Result<()> {
    let rel = stack_poses(bevs, poses)?;
    // SAFETY: `MaybeUninit<f32>` has the layout of `f32`, and the kernel only ever writes
    // initialised values through this view, so `out` stays initialised whatever happens.
    let out = unsafe { &mut *(out as *mut [f32] as *mut [MaybeUninit<f32>]) };
    warp_frames_into(bevs, &rel, grid, "temporal_stack", out)
}

/// Each frame's pose in the last frame (`relative_poses`), one per BEV.
fn stack_poses(bevs: &BevStack, poses: &[[f64; 3]]) -> Result<Vec<Se2>> {
    if poses.len() != bevs.count {
        return Err(BevlocError::shape("poses", format!("({}, 3) (one per BEV)", bevs.count), format!("({}, 3)", poses.len())));
    }
    Ok(relative_poses(poses)?.into_iter().map(|p| Se2 { x: p[0], y: p[1], yaw: p[2] }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::FRAC_PI_2;

    /// The definition, cell by cell: the source point of each output cell's centre, its
    /// continuous index, bilinear with zeros outside (f64 throughout).
    fn warp_direct(bev: &[f32], c: usize, nx: usize, ny: usize, t: [f64; 3], g: &PlaneGrid) -> Vec<f64> {
        let ([vx, vy], [x0, y0]) = (g.voxel_xy, g.origin_xy);
        let (s, co) = t[2].sin_cos();
        let mut out = vec![0.0; c * nx * ny];
        for i in 0..nx {
            for j in 0..ny {
                let (px, py) = (x0 + (i as f64 + 0.5) * vx, y0 + (j as f64 + 0.5) * vy);
                let fi = (t[0] + co * px - s * py - x0) / vx - 0.5;
                let fj = (t[1] + s * px + co * py - y0) / vy - 0.5;
                let (i0, j0) = (fi.floor(), fj.floor());
                let (a, b) = (fi - i0, fj - j0);
                for (di, dj, w) in [(0, 0, (1.0 - a) * (1.0 - b)), (0, 1, (1.0 - a) * b), (1, 0, a * (1.0 - b)), (1, 1, a * b)] {
                    let (ii, jj) = (i0 as i64 + di, j0 as i64 + dj);
                    if ii >= 0 && jj >= 0 && (ii as usize) < nx && (jj as usize) < ny {
                        for ch in 0..c {
                            out[(ch * nx + i) * ny + j] += w * bev[(ch * nx + ii as usize) * ny + jj as usize] as f64;
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn random_warps_match_the_definition() {
        // Random grids (square or not, anisotropic cells, 1-cell-wide planes) and poses: general,
        // exact half-cell shifts and quarter turns (neighbours exactly on the inner run's
        // bounds), tiny motions, and far away; every cell must be written (the output is not
        // zeroed first).
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for trial in 0..2000 {
            let (nx, ny) = if trial % 9 == 0 { (107, 107) } else { (rng.random_range(1..24), rng.random_range(1..24)) };
            let c = rng.random_range(1..20);
            let vx = rng.random_range(0.1..2.0);
            let vy = if trial % 3 == 0 { vx } else { rng.random_range(0.1..2.0) };
            let g = PlaneGrid::new([vx, vy], [-0.5 * nx as f64 * vx, -0.5 * ny as f64 * vy + (trial % 2) as f64 * 0.37]).unwrap();
            let t = match trial % 4 {
                0 => [rng.random_range(-0.4..0.4) * nx as f64 * vx, rng.random_range(-0.4..0.4) * ny as f64 * vy, rng.random_range(-3.2..3.2)],
                1 => [vx * 0.5 * rng.random_range(-4..=4) as f64, vy * 0.5 * rng.random_range(-4..=4) as f64, FRAC_PI_2 * rng.random_range(-2..=2) as f64],
                2 => [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(-0.03..0.03)],
                _ => [rng.random_range(-2.0..2.0) * nx as f64 * vx, rng.random_range(-2.0..2.0) * ny as f64 * vy, rng.random_range(-3.2..3.2)],
            };
            let bev: Vec<f32> = (0..c * nx * ny).map(|_| rng.random_range(-1.0..1.0)).collect();
            let s = BevStack::new(&bev, 1, c, nx, ny, "bev").unwrap();
            let got = warp_bev(&s, t, &g).unwrap();
            let want = warp_direct(&bev, c, nx, ny, t, &g);
            for (q, (a, e)) in got.iter().zip(&want).enumerate() {
                assert!((*a as f64 - e).abs() < 1e-5, "trial {trial}: {nx} x {ny}, T {t:?}, cell {q}: {a} vs {e}");
            }
        }
    }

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
        // Into a caller's buffer (holding other values first): the same values.
        let mut into = vec![f32::NAN; bevs.len()];
        temporal_stack_into(&s, &poses, &grid(n), &mut into).unwrap();
        assert_eq!(into, out);
        assert!(matches!(temporal_stack_into(&s, &poses, &grid(n), &mut into[1..]), Err(BevlocError::Shape { .. })));
        assert!(matches!(BevStack::new(&[], 0, 1, 1, 1, "bevs"), Err(BevlocError::Empty { .. })));
        assert!(matches!(warp_bev(&one, [f64::NAN, 0.0, 0.0], &grid(n)), Err(BevlocError::Value { .. })));
    }
}
