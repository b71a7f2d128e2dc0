//! Voxel pooling: per-voxel MEAN of point features (count-aware), then MAX over the occupied
//! voxels of each z pillar -> a BEV `(C, nx, ny)` and its occupancy `(nx, ny)`; plus the sorted
//! segments the differentiable torch path needs.
//!
//! Algorithm (no dense `C × voxels` volume): one pass counts the points per voxel and numbers the
//! occupied voxels in ascending flat order (`slot`s; a pillar is then a contiguous range of slots
//! because `k` is the fastest index). The points are cut into *runs* of consecutive entries with
//! the same voxel (neighbouring pixels mostly share a voxel). Channels are processed in blocks of
//! up to 16 in parallel: a run's features are summed in registers (f64, point order) and added
//! once into a compact `block × slots` accumulator, which stays in cache; then each pillar takes
//! the max of its voxels' means. Both feature layouts use the same operations in the same order,
//! so the fused `lift` path gives bit-identical results to `unproject -> voxelize -> pool_bev`.

use rayon::prelude::*;

use crate::error::{BevlocError, Result};

/// Channels per parallel task (the register block of the accumulation loop).
const BLOCK: usize = 16;

/// Point features, `n` points × `c` channels, either layout.
#[derive(Debug, Clone, Copy)]
pub struct Features<'a> {
    pub data: &'a [f32],
    pub n: usize,
    pub c: usize,
    /// `(C, N)` (true) or `(N, C)` (false).
    channel_major: bool,
}

impl<'a> Features<'a> {
    /// `(N, C)` row-major: a point's channels are contiguous.
    pub fn point_major(data: &'a [f32], n: usize, c: usize) -> Result<Self> {
        Self::checked(data, n, c, false, "(N, C)")
    }

    /// `(C, N)` row-major (a CNN feature map `(C, H', W')` with `N = H'·W'`).
    pub fn channel_major(data: &'a [f32], c: usize, n: usize) -> Result<Self> {
        Self::checked(data, n, c, true, "(C, N)")
    }

    fn checked(data: &'a [f32], n: usize, c: usize, channel_major: bool, layout: &str) -> Result<Self> {
        if c == 0 {
            return Err(BevlocError::empty("features"));
        }
        if data.len() != n * c {
            return Err(BevlocError::shape("features", format!("{layout} with N = {n}, C = {c}"), format!("{} values", data.len())));
        }
        Ok(Self { data, n, c, channel_major })
    }

}

/// A BEV `(C, nx, ny)` row-major and its occupancy `(nx, ny)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bev {
    pub data: Vec<f32>,
    pub occupancy: Vec<bool>,
    pub channels: usize,
    pub nx: usize,
    pub ny: usize,
}

/// Consecutive points `[start, start + len)` in one voxel (`slot` = its compact number).
#[derive(Debug, Clone, Copy)]
struct Run {
    start: u32,
    len: u32,
    slot: u32,
}

/// Occupied voxels in ascending flat order and the point runs that hit them.
struct Occupied {
    /// Points per occupied voxel (index = slot).
    counts: Vec<u32>,
    /// Pillar `i·ny + j` of each group of slots, with the group's first slot; closed by a
    /// sentinel `(usize::MAX, slots)`.
    pillars: Vec<(usize, usize)>,
    runs: Vec<Run>,
}

/// Grids up to this many voxels always use a dense voxel -> slot table (4 bytes per voxel).
const DENSE_MIN: usize = 1 << 20;

/// Voxel -> slot, for occupied voxels only.
enum SlotLookup {
    Dense(Vec<u32>),
    Sorted(Vec<usize>),
}

impl SlotLookup {
    #[inline]
    fn slot(&self, voxel: usize) -> u32 {
        match self {
            Self::Dense(table) => table[voxel],
            // Every looked-up voxel is occupied, so the search finds it.
            Self::Sorted(voxels) => voxels.binary_search(&voxel).unwrap_or_else(|i| i) as u32,
        }
    }
}

fn occupied(voxel_idx: &[i64], shape: [usize; 3]) -> Result<Occupied> {
    let total = shape[0] * shape[1] * shape[2];
    if voxel_idx.len() > u32::MAX as usize {
        return Err(BevlocError::value("voxel_idx", format!("at most {} points, got {}", u32::MAX, voxel_idx.len())));
    }
    for (p, &v) in voxel_idx.iter().enumerate() {
        if v < -1 || v >= total as i64 {
            return Err(BevlocError::out_of_bounds(
                "voxel_idx",
                format!("entry {p} is {v}: expected -1 or a flat index in [0, {total}) for shape {shape:?}"),
            ));
        }
    }
    // Occupied voxels in ascending order with their point counts, and a voxel -> slot map: a
    // dense table when the grid is not much larger than the point set, else a sorted list.
    let (occupied, counts, lookup) = if total <= DENSE_MIN.max(8 * voxel_idx.len()) {
        let mut table = vec![0u32; total];
        for &v in voxel_idx.iter().filter(|&&v| v >= 0) {
            table[v as usize] += 1;
        }
        let mut occupied = Vec::new();
        let mut counts = Vec::new();
        for (v, s) in table.iter_mut().enumerate() {
            if *s > 0 {
                occupied.push(v);
                counts.push(*s);
                *s = (counts.len() - 1) as u32;
            }
        }
        (occupied, counts, SlotLookup::Dense(table))
    } else {
        let mut sorted: Vec<usize> = voxel_idx.iter().filter(|&&v| v >= 0).map(|&v| v as usize).collect();
        sorted.sort_unstable();
        let mut occupied: Vec<usize> = Vec::new();
        let mut counts: Vec<u32> = Vec::new();
        for same in sorted.chunk_by(|a, b| a == b) {
            occupied.push(same[0]);
            counts.push(same.len() as u32);
        }
        let lookup = SlotLookup::Sorted(occupied.clone());
        (occupied, counts, lookup)
    };
    // Group the slots by pillar (`k` is the fastest index, so a pillar's slots are contiguous).
    let nz = shape[2];
    let mut pillars: Vec<(usize, usize)> = Vec::new();
    for (slot, &v) in occupied.iter().enumerate() {
        let pillar = v / nz;
        if pillars.last().is_none_or(|&(q, _)| q != pillar) {
            pillars.push((pillar, slot));
        }
    }
    pillars.push((usize::MAX, counts.len()));
    // Runs of consecutive points in the same voxel.
    let mut runs = Vec::new();
    let mut p = 0usize;
    while p < voxel_idx.len() {
        let v = voxel_idx[p];
        let start = p;
        p += 1;
        if v < 0 {
            continue;
        }
        while p < voxel_idx.len() && voxel_idx[p] == v {
            p += 1;
        }
        runs.push(Run { start: start as u32, len: (p - start) as u32, slot: lookup.slot(v as usize) });
    }
    Ok(Occupied { counts, pillars, runs })
}

/// Sum the features of every run into `acc[b * slots + slot]` for channels `c0 .. c0 + B`,
/// reading the `B` channels of a point together (for point-major features).
#[inline(never)]
fn accumulate_points<const B: usize>(f: &Features, c0: usize, runs: &[Run], slots: usize, acc: &mut [f64]) {
    for r in runs {
        let mut reg = [0f64; B];
        for p in r.start as usize..(r.start + r.len) as usize {
            let row = &f.data[p * f.c + c0..p * f.c + c0 + B];
            for (x, &v) in reg.iter_mut().zip(row) {
                *x += v as f64;
            }
        }
        for (b, x) in reg.into_iter().enumerate() {
            acc[b * slots + r.slot as usize] += x;
        }
    }
}

/// Points per transposed tile in `accumulate_planes`.
const TILE: usize = 256;

/// The same sums for channel-major features. Reading the `B` planes side by side point by point
/// would alias in the caches (plane sizes are often multiples of 4 KiB), and summing one plane at
/// a time makes each run a serial chain of additions; instead the `B` planes are copied, a tile
/// of consecutive points at a time, into a small point-major buffer (each plane read
/// sequentially), and the runs are summed from there exactly as in `accumulate_points` (same
/// operations in the same order, hence identical bits).
#[inline(never)]
fn accumulate_planes<const B: usize>(f: &Features, c0: usize, runs: &[Run], slots: usize, acc: &mut [f64]) {
    let mut tile = [[0f32; B]; TILE];
    // The tile holds points [t0, t1).
    let (mut t0, mut t1) = (0usize, 0usize);
    for r in runs {
        let (mut p, end) = (r.start as usize, (r.start + r.len) as usize);
        let mut reg = [0f64; B];
        while p < end {
            if p < t0 || p >= t1 {
                t0 = p;
                t1 = (p + TILE).min(f.n);
                for b in 0..B {
                    let plane = &f.data[(c0 + b) * f.n + t0..(c0 + b) * f.n + t1];
                    for (row, &v) in tile.iter_mut().zip(plane) {
                        row[b] = v;
                    }
                }
            }
            let stop = end.min(t1);
            for row in &tile[p - t0..stop - t0] {
                for (x, &v) in reg.iter_mut().zip(row) {
                    *x += v as f64;
                }
            }
            p = stop;
        }
        for (b, x) in reg.into_iter().enumerate() {
            acc[b * slots + r.slot as usize] += x;
        }
    }
}

/// Means of a channel block, then the max over each pillar, written into `out` (`B` planes).
fn block_bev<const B: usize>(f: &Features, c0: usize, occ: &Occupied, plane: usize, out: &mut [f32]) {
    let slots = occ.counts.len();
    let mut acc = vec![0f64; slots * B];
    if f.channel_major {
        accumulate_planes::<B>(f, c0, &occ.runs, slots, &mut acc);
    } else {
        accumulate_points::<B>(f, c0, &occ.runs, slots, &mut acc);
    }
    for b in 0..B {
        let acc = &acc[b * slots..(b + 1) * slots];
        let out = &mut out[b * plane..(b + 1) * plane];
        for w in occ.pillars.windows(2) {
            let (pillar, first) = w[0];
            let last = w[1].1;
            let mut m = f32::NEG_INFINITY;
            for (sum, &count) in acc[first..last].iter().zip(&occ.counts[first..last]) {
                let mean = (sum / count as f64) as f32;
                // NaN-propagating max, like numpy's.
                if mean.is_nan() || mean > m {
                    m = mean;
                }
            }
            out[pillar] = m;
        }
    }
}

/// Per-voxel mean then pillar max. `voxel_idx[p]` is the flat voxel of point `p` (`-1` = none;
/// anything else outside `[0, nx·ny·nz)` is an `OutOfBounds` error). Empty pillars are 0 and
/// unoccupied. Runs in the bevloc pool, channel blocks in parallel.
pub fn pool_bev(features: &Features, voxel_idx: &[i64], shape: [usize; 3]) -> Result<Bev> {
    if voxel_idx.len() != features.n {
        return Err(BevlocError::shape("voxel_idx", format!("({},) (one per feature row)", features.n), format!("({},)", voxel_idx.len())));
    }
    let (nx, ny) = (shape[0], shape[1]);
    let plane = nx * ny;
    let c = features.c;
    let mut data = vec![0f32; c * plane];
    crate::parallel::install("pool_bev", || {
        let occ = occupied(voxel_idx, shape)?;
        // Tasks: blocks of 16 channels, the remainder in blocks of 4 and 1.
        let mut blocks = Vec::new();
        let mut c0 = 0;
        for b in [BLOCK, 4, 1] {
            while c - c0 >= b {
                blocks.push((c0, b));
                c0 += b;
            }
        }
        let mut chunks: Vec<(usize, usize, &mut [f32])> = Vec::with_capacity(blocks.len());
        let mut rest: &mut [f32] = &mut data;
        for &(c0, b) in &blocks {
            let (head, tail) = rest.split_at_mut(b * plane);
            chunks.push((c0, b, head));
            rest = tail;
        }
        chunks.into_par_iter().for_each(|(c0, b, out)| match b {
            BLOCK => block_bev::<BLOCK>(features, c0, &occ, plane, out),
            4 => block_bev::<4>(features, c0, &occ, plane, out),
            _ => block_bev::<1>(features, c0, &occ, plane, out),
        });
        let mut occupancy = vec![false; plane];
        for w in occ.pillars.windows(2) {
            occupancy[w[0].0] = true;
        }
        Ok(occupancy)
    })
    .map(|occupancy| Bev { data, occupancy, channels: c, nx, ny })
}

/// Sorted segments of the valid entries (`>= 0`) of `voxel_idx`, for the cumsum trick.
#[derive(Debug, Clone, PartialEq)]
pub struct Segments {
    /// Indices of the valid entries, sorted by voxel id (stable: ties keep input order).
    pub order: Vec<i64>,
    /// `S + 1` boundaries: segment `s` is `order[starts[s]..starts[s + 1]]`.
    pub starts: Vec<i64>,
    /// The voxel id of each segment, ascending.
    pub voxels: Vec<i64>,
}

/// Group the entries `>= 0` of `voxel_idx` by voxel id (negative entries are dropped).
pub fn voxel_segments(voxel_idx: &[i64]) -> Result<Segments> {
    crate::parallel::install("voxel_segments", || {
        let mut keyed: Vec<(i64, i64)> = voxel_idx.iter().enumerate().filter(|(_, &v)| v >= 0).map(|(i, &v)| (v, i as i64)).collect();
        // (voxel, index) pairs are distinct, so an unstable sort of the pairs is a stable sort by voxel.
        keyed.par_sort_unstable();
        let mut order = Vec::with_capacity(keyed.len());
        let mut starts = Vec::new();
        let mut voxels = Vec::new();
        for (pos, &(v, i)) in keyed.iter().enumerate() {
            if voxels.last() != Some(&v) {
                voxels.push(v);
                starts.push(pos as i64);
            }
            order.push(i);
        }
        starts.push(keyed.len() as i64);
        Ok(Segments { order, starts, voxels })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_then_pillar_max_by_hand() {
        // Grid 2 x 1 x 3. Pillar (0, 0): voxel 0 gets features 1 and 3 (mean 2), voxel 2 gets 5.
        // Pillar (1, 0): voxel 4 gets -1 and -3 (mean -2): the max of an all-negative pillar is
        // negative, not 0. Point 4 is invalid.
        let feats = [1.0, 10.0, 3.0, 30.0, 5.0, 0.0, -1.0, 1.0, 100.0, 100.0, -3.0, 3.0];
        let idx = [0, 0, 2, 4, -1, 4];
        let f = Features::point_major(&feats, 6, 2).unwrap();
        let bev = pool_bev(&f, &idx, [2, 1, 3]).unwrap();
        assert_eq!(bev.data, vec![5.0, -2.0, 20.0, 2.0]);
        assert_eq!(bev.occupancy, vec![true, true]);
    }

    #[test]
    fn empty_pillars_are_zero_and_unoccupied() {
        let f = Features::point_major(&[7.0], 1, 1).unwrap();
        let bev = pool_bev(&f, &[5], [2, 2, 2]).unwrap(); // voxel 5 = pillar 2 (i = 1, j = 0), k = 1
        assert_eq!(bev.data, vec![0.0, 0.0, 7.0, 0.0]);
        assert_eq!(bev.occupancy, vec![false, false, true, false]);
        let none = pool_bev(&Features::point_major(&[], 0, 3).unwrap(), &[], [2, 2, 2]).unwrap();
        assert!(none.data.iter().all(|&v| v == 0.0) && none.occupancy.iter().all(|&o| !o));
    }

    #[test]
    fn layouts_and_channel_blocks_agree_with_a_direct_sum() {
        // 37 channels exercise the 16-, 4- and 1-channel blocks.
        let (n, c, shape) = (500usize, 37usize, [4usize, 3usize, 5usize]);
        let idx: Vec<i64> = (0..n).map(|p| if p % 11 == 0 { -1 } else { ((p / 3) * 7 % 60) as i64 }).collect();
        let pm: Vec<f32> = (0..n * c).map(|i| ((i * 31) % 97) as f32 * 0.1 - 4.0).collect();
        let cm: Vec<f32> = (0..c * n).map(|i| pm[(i % n) * c + i / n]).collect();
        let a = pool_bev(&Features::point_major(&pm, n, c).unwrap(), &idx, shape).unwrap();
        let b = pool_bev(&Features::channel_major(&cm, c, n).unwrap(), &idx, shape).unwrap();
        assert_eq!(a, b);
        // Direct: dense sums and counts.
        let v = 60;
        let mut sum = vec![0f64; v * c];
        let mut cnt = vec![0usize; v];
        for p in 0..n {
            if idx[p] >= 0 {
                cnt[idx[p] as usize] += 1;
                for ch in 0..c {
                    sum[idx[p] as usize * c + ch] += pm[p * c + ch] as f64;
                }
            }
        }
        for ch in 0..c {
            for pillar in 0..12 {
                let means: Vec<f64> = (0..5).map(|k| pillar * 5 + k).filter(|&vx| cnt[vx] > 0).map(|vx| sum[vx * c + ch] / cnt[vx] as f64).collect();
                let want = means.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let want = if means.is_empty() { 0.0 } else { want };
                assert!((a.data[ch * 12 + pillar] as f64 - want).abs() < 1e-5, "ch {ch} pillar {pillar}");
            }
        }
    }

    #[test]
    fn a_huge_sparse_grid_uses_the_sorted_lookup_and_agrees() {
        // 2^26 voxels with 4 points: the sorted path; the same points in a small grid (same
        // pillar structure along z) give the same BEV values.
        let feats = [1.0, 2.0, 4.0, 8.0];
        let f = Features::point_major(&feats, 4, 1).unwrap();
        let big = [8192 * 8 * 1 + 8 * 3 + 2, -1, 8192 * 8 * 1 + 8 * 3 + 2, 5];
        let bev = pool_bev(&f, &big, [1024, 8192, 8]).unwrap();
        assert_eq!(bev.data[8192 + 3], 2.5); // pillar (1, 3): mean of 1 and 4
        assert_eq!(bev.data[0], 8.0); // pillar (0, 0), voxel k = 5
        assert_eq!(bev.occupancy.iter().filter(|&&o| o).count(), 2);
    }

    #[test]
    fn bad_indices_are_out_of_bounds_and_lengths_checked() {
        let f = Features::point_major(&[1.0, 2.0], 2, 1).unwrap();
        assert!(matches!(pool_bev(&f, &[0, 8], [2, 2, 2]), Err(BevlocError::OutOfBounds { .. })));
        assert!(matches!(pool_bev(&f, &[0, -2], [2, 2, 2]), Err(BevlocError::OutOfBounds { .. })));
        assert!(matches!(pool_bev(&f, &[0], [2, 2, 2]), Err(BevlocError::Shape { .. })));
        assert!(matches!(Features::point_major(&[], 0, 0), Err(BevlocError::Empty { .. })));
    }

    #[test]
    fn segments_are_sorted_stable_and_skip_invalid() {
        let s = voxel_segments(&[5, -1, 2, 5, 2, -7, 9]).unwrap();
        assert_eq!(s.order, vec![2, 4, 0, 3, 6]);
        assert_eq!(s.starts, vec![0, 2, 4, 5]);
        assert_eq!(s.voxels, vec![2, 5, 9]);
        let e = voxel_segments(&[-1, -1]).unwrap();
        assert!(e.order.is_empty() && e.voxels.is_empty() && e.starts == vec![0]);
    }
}
