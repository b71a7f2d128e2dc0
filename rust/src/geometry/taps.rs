//! Bilinear taps of one SE(2) warp of an `nx × ny` plane (see [`super::warp`] for the
//! definition), and their application to one plane.
//!
//! The source continuous index is affine in the output index `(i, j)`, so each output row's
//! inner run (all four neighbours inside) is solved for rather than tested cell by cell; only
//! the cells outside it are tested. On x86_64 the inner taps and samples use SSE2 (the
//! baseline, no runtime detection); other targets use scalar code with the same operations in
//! the same order, so the same results.

use std::mem::MaybeUninit;

use super::se::Se2;
use super::warp::PlaneGrid;

/// An output cell whose four neighbours are all inside: `base` is the top-left neighbour.
#[derive(Debug, Clone, Copy)]
struct Inner {
    /// The weights of `base`, `base + 1`, `base + ny`, `base + ny + 1`.
    w: [f32; 4],
    base: u32,
}

/// A border cell: up to four in-bounds neighbours (`n` of them).
#[derive(Debug, Clone, Copy)]
struct Border {
    out: u32,
    n: u32,
    idx: [u32; 4],
    w: [f32; 4],
}

/// Bilinear taps of one warp on an `nx × ny` plane, row by row. Output row `i` is
/// `0 | inner | 0` with the inner run over `rows[i] = (lo, hi)` (its taps consecutive in
/// `inner`, rows in order); the border cells (some neighbour outside, some inside) lie in the
/// zero parts and overwrite them. Invariant (established by [`taps`]): `lo <= hi <= ny`,
/// `inner.len()` is the sum of the runs, every inner `base + ny + 1 < plane`, every border
/// `out < plane` and `idx[..n] < plane`.
pub(super) struct Taps {
    rows: Vec<(u32, u32)>,
    inner: Vec<Inner>,
    border: Vec<Border>,
    /// The pose is exactly the identity: the warp is a copy.
    identity: bool,
    nx: usize,
    ny: usize,
}

/// The source continuous index `(fi, fj)` of output cell `(i, j)`, affine in `(i, j)`: row `i`
/// starts at `(fi0 + i·dii, fj0 + i·dji)` and steps by `(dij, djj)` per `j`.
#[derive(Debug, Clone, Copy)]
struct Affine {
    fi0: f64,
    fj0: f64,
    dii: f64,
    dij: f64,
    dji: f64,
    djj: f64,
}

impl Affine {
    fn new(t: &Se2, grid: &PlaneGrid) -> Self {
        let [vx, vy] = grid.voxel_xy;
        let [x0, y0] = grid.origin_xy;
        let (s, c) = t.yaw.sin_cos();
        // The centre of cell (0, 0), mapped into the source frame, as a continuous index.
        let (px, py) = (x0 + 0.5 * vx, y0 + 0.5 * vy);
        Self {
            fi0: (t.x + c * px - s * py - x0) / vx - 0.5,
            fj0: (t.y + s * px + c * py - y0) / vy - 0.5,
            dii: c,
            dij: -s * vy / vx,
            dji: s * vx / vy,
            djj: c,
        }
    }

    /// Row `i`'s continuous index at `j = 0`.
    #[inline]
    fn row(&self, i: usize) -> (f64, f64) {
        (self.fi0 + i as f64 * self.dii, self.fj0 + i as f64 * self.dji)
    }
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

/// The smallest `j` in `[0, n]` with `pred(j)` (`pred(n)` counts as true), for a `pred` that is
/// false and then true along `j`; the walk starts at `guess` (exact up to rounding, so it takes
/// a step or two; any guess, NaN included, gives the same answer).
#[inline]
fn first(pred: impl Fn(usize) -> bool, guess: f64, n: usize) -> usize {
    let mut j = if guess >= n as f64 {
        n
    } else if guess > 0.0 {
        guess as usize
    } else {
        0
    };
    if j < n && !pred(j) {
        while j < n && !pred(j) {
            j += 1;
        }
    } else {
        while j > 0 && pred(j - 1) {
            j -= 1;
        }
    }
    j
}

/// The run of `j` in `[0, n)` with `lo <= r + j·d < hi`, the value computed exactly as the
/// kernel does (`r + (j as i64 as f64) * d`: both roundings are monotone in `j`, so the value is
/// monotone and the set is one run).
#[inline]
fn run(r: f64, d: f64, lo: f64, hi: f64, n: usize) -> (usize, usize) {
    let v = |j: usize| r + j as i64 as f64 * d;
    let (a, b) = if d > 0.0 {
        (first(|j| v(j) >= lo, ((lo - r) / d).ceil(), n), first(|j| v(j) >= hi, ((hi - r) / d).ceil(), n))
    } else if d < 0.0 {
        (first(|j| v(j) < hi, ((hi - r) / d).floor(), n), first(|j| v(j) < lo, ((lo - r) / d).floor(), n))
    } else if v(0) >= lo && v(0) < hi {
        (0, n)
    } else {
        (0, 0)
    };
    (a, b.max(a))
}

/// The bilinear weights of the neighbours `(i0, j0), (i0, j0 + 1), (i0 + 1, j0), (i0 + 1, j0 + 1)`.
#[inline]
fn weights(fi: f64, fj: f64, i0: i64, j0: i64) -> [f32; 4] {
    let (a, b) = (fi - i0 as f64, fj - j0 as f64);
    [((1.0 - a) * (1.0 - b)) as f32, ((1.0 - a) * b) as f32, (a * (1.0 - b)) as f32, (a * b) as f32]
}

/// The tap of inner cell `j` of the row starting at `(ri, rj)` (`0 <= fi < nx - 1`,
/// `0 <= fj < ny - 1`, so `nx, ny >= 2` and, as `nx·ny <= u32::MAX`, both `< 2^31`).
#[cfg(not(target_arch = "x86_64"))]
#[inline]
fn inner_tap(ri: f64, rj: f64, a: &Affine, j: usize, ny: usize) -> Inner {
    let (fi, fj) = (ri + j as i64 as f64 * a.dij, rj + j as i64 as f64 * a.djj);
    // Both >= 0 here, so truncation is the floor.
    let (i0, j0) = (fi as i64, fj as i64);
    Inner { base: (i0 as usize * ny + j0 as usize) as u32, w: weights(fi, fj, i0, j0) }
}

/// `inner_tap` on SSE2 with `(fi, fj)` in one register: the same operations on the same
/// values (products in f64, then rounded to f32), so the same taps.
#[cfg(target_arch = "x86_64")]
#[inline]
fn inner_tap(ri: f64, rj: f64, a: &Affine, j: usize, ny: usize) -> Inner {
    use std::arch::x86_64::*;
    // SAFETY: SSE2 is part of the x86_64 baseline; `w` holds the four f32 stored.
    unsafe {
        let f = _mm_add_pd(_mm_set_pd(rj, ri), _mm_mul_pd(_mm_set1_pd(j as i64 as f64), _mm_set_pd(a.djj, a.dij)));
        debug_assert!({
            let [fi, fj]: [f64; 2] = std::mem::transmute(f);
            fi >= 0.0 && fj >= 0.0 && fi < i32::MAX as f64 && fj < i32::MAX as f64
        });
        // [i0, j0]: truncation, the floor as both are >= 0 and < 2^31.
        let q = _mm_cvttpd_epi32(f);
        let frac = _mm_sub_pd(f, _mm_cvtepi32_pd(q)); // [a, b]
        let rest = _mm_sub_pd(_mm_set1_pd(1.0), frac); // [1 - a, 1 - b]
        let bs = _mm_unpackhi_pd(rest, frac); // [1 - b, b]
        let top = _mm_cvtpd_ps(_mm_mul_pd(_mm_unpacklo_pd(rest, rest), bs)); // [(1-a)(1-b), (1-a)b]
        let bottom = _mm_cvtpd_ps(_mm_mul_pd(_mm_unpacklo_pd(frac, frac), bs)); // [a(1-b), ab]
        let mut w = [0f32; 4];
        _mm_storeu_ps(w.as_mut_ptr(), _mm_movelh_ps(top, bottom));
        let (i0, j0) = (_mm_cvtsi128_si32(q) as u32, _mm_cvtsi128_si32(_mm_shuffle_epi32::<1>(q)) as u32);
        Inner { base: i0 * ny as u32 + j0, w }
    }
}

/// The border cell `out` sampling `(fi, fj)`, or `None` when no neighbour is inside.
#[inline]
fn border_cell(fi: f64, fj: f64, nx: usize, ny: usize, out: u32) -> Option<Border> {
    // Also rejects NaN; far-away cells have no neighbour inside.
    if !(fi > -1.0 && fi < nx as f64 && fj > -1.0 && fj < ny as f64) {
        return None;
    }
    let (i0, j0) = (floor_i64(fi), floor_i64(fj));
    let w = weights(fi, fj, i0, j0);
    let mut cell = Border { out, n: 0, idx: [0; 4], w: [0.0; 4] };
    for (k, (di, dj)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
        let (ii, jj) = (i0 + di, j0 + dj);
        if ii >= 0 && jj >= 0 && ii < nx as i64 && jj < ny as i64 {
            cell.idx[cell.n as usize] = (ii as usize * ny + jj as usize) as u32;
            cell.w[cell.n as usize] = w[k];
            cell.n += 1;
        }
    }
    Some(cell)
}

pub(super) fn taps(t: &Se2, grid: &PlaneGrid, nx: usize, ny: usize) -> Taps {
    let identity = t.x == 0.0 && t.y == 0.0 && t.yaw == 0.0;
    let mut taps = Taps { rows: Vec::new(), inner: Vec::new(), border: Vec::new(), identity, nx, ny };
    if identity {
        return taps;
    }
    let a = Affine::new(t, grid);
    taps.rows.reserve(nx);
    taps.inner.reserve(nx * ny);
    for i in 0..nx {
        let (ri, rj) = a.row(i);
        // Inner: 0 <= fi < nx - 1 and 0 <= fj < ny - 1 (then floor(fi) + 1 < nx, ...).
        let (ia, ib) = run(ri, a.dij, 0.0, (nx - 1) as f64, ny);
        let (ja, jb) = run(rj, a.djj, 0.0, (ny - 1) as f64, ny);
        let (lo, hi) = (ia.max(ja), ib.min(jb));
        let (lo, hi) = if lo < hi { (lo, hi) } else { (0, 0) };
        taps.rows.push((lo as u32, hi as u32));
        // `extend` over a range: one capacity check per row, not per cell.
        taps.inner.extend((lo..hi).map(|j| inner_tap(ri, rj, &a, j, ny)));
        for j in (0..lo).chain(hi..ny) {
            let (fi, fj) = (ri + j as i64 as f64 * a.dij, rj + j as i64 as f64 * a.djj);
            if let Some(cell) = border_cell(fi, fj, nx, ny, (i * ny + j) as u32) {
                taps.border.push(cell);
            }
        }
    }
    taps
}

/// `out[k] = (w0·s[b] + w2·s[b + ny]) + (w1·s[b + 1] + w3·s[b + ny + 1])` with `(w, b) = run[k]`,
/// four cells at a time (SSE2: one 2 + 2 load per cell, the four sums by a transpose).
///
/// # Safety
/// `out.len() == run.len()` and every `run[k].base + ny + 1 < src.len()`.
#[cfg(target_arch = "x86_64")]
#[inline]
unsafe fn sample_run(src: &[f32], ny: usize, run: &[Inner], out: &mut [MaybeUninit<f32>]) {
    use std::arch::x86_64::*;
    debug_assert_eq!(out.len(), run.len());
    let (s, o) = (src.as_ptr(), out.as_mut_ptr() as *mut f32);
    let n = run.len();
    let mut k = 0;
    while k + 4 <= n {
        // The four neighbours of cell k + q as [s00, s01, s10, s11], times their weights.
        let cell = |q: usize| {
            let t = run.get_unchecked(k + q);
            let p = s.add(t.base as usize);
            // Two unaligned 8-byte loads (`_mm_load_sd` would need 8-byte alignment).
            let (top, bottom) = ((p as *const f64).read_unaligned(), (p.add(ny) as *const f64).read_unaligned());
            let v = _mm_castpd_ps(_mm_set_pd(bottom, top));
            _mm_mul_ps(v, _mm_loadu_ps(t.w.as_ptr()))
        };
        let (m0, m1, m2, m3) = (cell(0), cell(1), cell(2), cell(3));
        // [m0.0 + m0.2, m1.0 + m1.2, m0.1 + m0.3, m1.1 + m1.3], the same for cells 2 and 3.
        let t01 = _mm_add_ps(_mm_unpacklo_ps(m0, m1), _mm_unpackhi_ps(m0, m1));
        let t23 = _mm_add_ps(_mm_unpacklo_ps(m2, m3), _mm_unpackhi_ps(m2, m3));
        _mm_storeu_ps(o.add(k), _mm_add_ps(_mm_movelh_ps(t01, t23), _mm_movehl_ps(t23, t01)));
        k += 4;
    }
    while k < n {
        let t = run.get_unchecked(k);
        *o.add(k) = sample(s, ny, t);
        k += 1;
    }
}

/// `sample_run` without SIMD (same sums in the same order).
///
/// # Safety
/// As for the SSE2 version.
#[cfg(not(target_arch = "x86_64"))]
#[inline]
unsafe fn sample_run(src: &[f32], ny: usize, run: &[Inner], out: &mut [MaybeUninit<f32>]) {
    debug_assert_eq!(out.len(), run.len());
    for (d, t) in out.iter_mut().zip(run) {
        d.write(sample(src.as_ptr(), ny, t));
    }
}

/// One inner cell, summed as the SIMD lanes are.
///
/// # Safety
/// `t.base + ny + 1` is in bounds of the plane at `s`.
#[inline(always)]
unsafe fn sample(s: *const f32, ny: usize, t: &Inner) -> f32 {
    let b = t.base as usize;
    let w = &t.w;
    (w[0] * *s.add(b) + w[2] * *s.add(b + ny)) + (w[1] * *s.add(b + 1) + w[3] * *s.add(b + ny + 1))
}

/// Warp one plane `src` into `dst` (both `nx × ny`); writes every cell of `dst` (each row:
/// zeros, the inner run, zeros, then the border cells over the zeros).
///
/// `next`: the plane warped after this one (if any), fetched into the cache a slice per row
/// meanwhile: a rotated warp reads its source along slanted lines, which the hardware
/// prefetcher does not follow, and the stack's planes come from memory, not the cache.
pub(super) fn apply(taps: &Taps, src: &[f32], dst: &mut [MaybeUninit<f32>], next: Option<&[f32]>) {
    let ny = taps.ny;
    let plane = taps.nx * ny;
    assert!(src.len() == plane && dst.len() == plane, "warp: plane buffers do not match the taps");
    if taps.identity {
        dst.write_copy_of_slice(src);
        return;
    }
    let mut k = 0;
    // 16 f32 per 64-byte line; row `i` prefetches lines `i·L/nx .. (i + 1)·L/nx`.
    let lines = plane.div_ceil(16);
    for (i, (row, &(lo, hi))) in dst.chunks_exact_mut(ny).zip(&taps.rows).enumerate() {
        if let Some(n) = next {
            for line in i * lines / taps.nx..(i + 1) * lines / taps.nx {
                prefetch(n, line * 16);
            }
        }
        let (lo, hi) = (lo as usize, hi as usize);
        row[..lo].fill(MaybeUninit::new(0.0));
        row[hi..].fill(MaybeUninit::new(0.0));
        let run = &taps.inner[k..k + (hi - lo)];
        k += hi - lo;
        // SAFETY: `Taps` invariant: every `base + ny + 1 < plane = src.len()` (asserted above).
        unsafe { sample_run(src, ny, run, &mut row[lo..hi]) };
    }
    for t in &taps.border {
        let mut v = 0.0f32;
        for q in 0..t.n as usize {
            v += t.w[q] * src[t.idx[q] as usize];
        }
        dst[t.out as usize].write(v);
    }
}

/// Hint that `s[k]` is read soon (into the L2 cache); no effect off x86_64.
#[inline(always)]
fn prefetch(s: &[f32], k: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(v) = s.get(k) {
        // SAFETY: a prefetch only hints the cache; the address is in bounds anyway.
        unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T1 }>(v as *const f32 as *const i8) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, k);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn run_is_the_set_of_cells_in_bounds() {
        // Against the brute-force set, for slopes of both signs, zero, tiny and huge, bounds
        // hit exactly, and NaN / infinite starts.
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let specials = [0.0, -0.0, 1e-300, -1e-300, 1e300, f64::INFINITY, f64::NAN];
        for trial in 0..20000 {
            let n = rng.random_range(0..40);
            let hi = rng.random_range(1..30) as f64;
            let (r, d) = match trial % 5 {
                0 => (rng.random_range(-50.0..50.0), rng.random_range(-3.0..3.0)),
                1 => (rng.random_range(-20..20) as f64 * 0.5, rng.random_range(-4..=4) as f64 * 0.25),
                2 => (rng.random_range(-50.0..50.0), specials[rng.random_range(0..specials.len())]),
                3 => (specials[rng.random_range(0..specials.len())], rng.random_range(-3.0..3.0)),
                _ => (rng.random_range(-1.0..1.0) * hi, rng.random_range(-1.0..1.0) * 1e-9),
            };
            let inside: Vec<usize> = (0..n).filter(|&j| {
                let v = r + j as i64 as f64 * d;
                v >= 0.0 && v < hi
            }).collect();
            let (a, b) = run(r, d, 0.0, hi, n);
            assert!(a <= b && b <= n, "r {r}, d {d}, hi {hi}, n {n}: ({a}, {b})");
            if inside.is_empty() {
                assert_eq!(a, b, "r {r}, d {d}, hi {hi}, n {n}");
            } else {
                assert_eq!((a, b), (inside[0], inside[inside.len() - 1] + 1), "r {r}, d {d}, hi {hi}, n {n}");
                assert_eq!(inside.len(), b - a, "not one run: r {r}, d {d}, hi {hi}, n {n}");
            }
        }
    }
}
