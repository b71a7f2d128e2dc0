//! Rotated, scaled chips sampled bilinearly at (u, v, yaw): the layout is documented in the
//! module root (`tiling`). Parallel over all chip rows of the batch, so one large chip and many
//! small ones both keep every thread busy.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::image::ImageView;
use super::lanes::{bilinear, store4, store_n, Lanes};
use crate::error::{fmt_shape, BevlocError, Result};
use crate::parallel;

/// Rows at least this far (pixels) inside the valid rectangle take the fixed-point fast path.
const INTERIOR_MARGIN: f64 = 1e-6;

/// A batch of chips: `data` is `(B, S, S, C)` row-major, `valid` is `(B, S, S)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chips {
    pub data: Vec<f32>,
    pub valid: Vec<bool>,
    pub batch: usize,
    pub size: usize,
    pub channels: usize,
}

/// The sample positions of one chip row: `(u, v) = (u0 + j du, v0 + j dv)`, `j = 0..S`.
#[derive(Debug, Clone, Copy)]
struct RowLine {
    u0: f64,
    v0: f64,
    du: f64,
    dv: f64,
}

/// Read-only context shared by every row: the image and its valid coordinate range.
struct Sampler<'a, T> {
    data: &'a [T],
    height: usize,
    width: usize,
    channels: usize,
    max_u: f64,
    max_v: f64,
    /// Offsets (in elements) to the right and lower neighbours; 0 on a 1-pixel-wide/high image,
    /// where the only valid coordinate is 0 and the neighbour's weight is 0 anyway.
    right: usize,
    down: usize,
}

impl<'a, T: Lanes> Sampler<'a, T> {
    fn new(image: &ImageView<'a, T>) -> Self {
        let (h, w, c) = (image.height(), image.width(), image.channels());
        Self {
            data: image.data(),
            height: h,
            width: w,
            channels: c,
            max_u: (w - 1) as f64,
            max_v: (h - 1) as f64,
            right: if w > 1 { c } else { 0 },
            down: if h > 1 { w * c } else { 0 },
        }
    }

    #[inline(always)]
    fn inside(&self, u: f64, v: f64) -> bool {
        u >= 0.0 && u <= self.max_u && v >= 0.0 && v <= self.max_v
    }

    /// The top-left pixel of the bilinear cell of an in-bounds `(u, v)`, and the weights of its
    /// right and lower neighbours. The cell is clamped so that `u = W - 1` uses cell `W - 2`
    /// with weight 1 on its right column (likewise for `v`).
    #[inline(always)]
    fn cell(&self, u: f64, v: f64) -> (usize, f32, f32) {
        let iu = (u as usize).min(self.width.saturating_sub(2));
        let iv = (v as usize).min(self.height.saturating_sub(2));
        ((iv * self.width + iu) * self.channels, (u - iu as f64) as f32, (v - iv as f64) as f32)
    }

    /// One chip row with a compile-time channel count `C` (1, 3 or 4). Rows that lie inside
    /// the image with a margin (the common case) take a fast path; rows near or across an edge,
    /// and 1-pixel wide or high images, go sample by sample through `row_any`.
    #[inline(always)]
    fn row_fixed<const C: usize>(&self, line: RowLine, out: &mut [f32], ok: &mut [bool]) {
        // The 4-lane path reads one element past a 3-channel pixel, so with C = 3 it also keeps
        // off the image's last row (whose last pixel has nothing after it).
        let bottom_margin = if C == 3 { 1.0 } else { 0.0 };
        if self.right == C && self.down > 0 && self.row_in_interior(line, ok.len(), bottom_margin) {
            if C == 1 {
                self.row_interior_scalar(line, out);
            } else {
                self.row_interior_lanes::<C>(line, out);
            }
            ok.fill(true);
        } else {
            self.row_any(line, out, ok);
        }
    }

    /// Both ends of the row (hence all of it) at least `INTERIOR_MARGIN` px inside the valid
    /// rectangle, and `bottom` px more above its last row.
    #[inline(always)]
    fn row_in_interior(&self, line: RowLine, n: usize, bottom: f64) -> bool {
        let last = (n - 1) as f64;
        let (lo, hi_u, hi_v) = (INTERIOR_MARGIN, self.max_u - INTERIOR_MARGIN, self.max_v - INTERIOR_MARGIN - bottom);
        let ok = |u: f64, v: f64| u >= lo && u <= hi_u && v >= lo && v <= hi_v;
        ok(line.u0, line.v0) && ok(line.u0 + last * line.du, line.v0 + last * line.dv)
    }

    /// The fixed-point walk along an interior row: for every sample, the element offset of its
    /// cell's top-left pixel and its bilinear weights `(fu, fv)`. Positions step in 32.32 fixed
    /// point (exact integer steps, no float -> int conversion per sample). The interior margin
    /// (1e-6 px) exceeds the fixed-point drift (< 1e-8 px over a row), so every cell lies in
    /// `[0, W - 2] x [0, H - 2]`.
    #[inline(always)]
    fn walk(&self, line: RowLine, n: usize, channels: usize, mut f: impl FnMut(usize, usize, f32, f32)) {
        const ONE: f64 = (1u64 << 32) as f64;
        const INV: f32 = 1.0 / (1u64 << 32) as f32;
        let (mut u, mut v) = ((line.u0 * ONE).round() as i64, (line.v0 * ONE).round() as i64);
        let (du, dv) = ((line.du * ONE).round() as i64, (line.dv * ONE).round() as i64);
        let stride = self.width * channels;
        for j in 0..n {
            let (iu, iv) = ((u >> 32) as usize, (v >> 32) as usize);
            let (fu, fv) = ((u & 0xffff_ffff) as f32 * INV, (v & 0xffff_ffff) as f32 * INV);
            f(j, iv * stride + iu * channels, fu, fv);
            u += du;
            v += dv;
        }
    }

    /// Interior row, one channel.
    #[inline(always)]
    fn row_interior_scalar(&self, line: RowLine, out: &mut [f32]) {
        let (data, stride) = (self.data, self.width);
        self.walk(line, out.len(), 1, |j, p, fu, fv| {
            let top = &data[p..p + 2];
            let bottom = &data[p + stride..p + stride + 2];
            let t = top[0].to_f32() + fu * (top[1].to_f32() - top[0].to_f32());
            let s = bottom[0].to_f32() + fu * (bottom[1].to_f32() - bottom[0].to_f32());
            out[j] = t + fv * (s - t);
        });
    }

    /// Interior row, 3 or 4 channels interpolated together as the 4 lanes of one vector
    /// (`lanes`); with 3 channels the 4th lane reads the next pixel's first element and is
    /// overwritten by the next sample (the row's last sample stores only 3 lanes).
    #[inline(always)]
    fn row_interior_lanes<const C: usize>(&self, line: RowLine, out: &mut [f32])
    where
        T: Lanes,
    {
        let (data, stride) = (self.data, self.width * C);
        let n = out.len() / C;
        self.walk(line, n, C, |j, p, fu, fv| {
            // One bounds check covers all four neighbours (top row at 0, bottom row at stride).
            let quad = &data[p..p + stride + C + 4];
            let (top, bottom) = (&quad[..C + 4], &quad[stride..]);
            let px = bilinear(T::load4(top), T::load4(&top[C..]), T::load4(bottom), T::load4(&bottom[C..]), fu, fv);
            if C == 4 || j + 1 < n {
                store4(px, &mut out[j * C..]);
            } else {
                store_n(px, &mut out[j * C..], C);
            }
        });
    }

    /// Hint the cache to fetch rows `rows` of the square `centre ± radius` (pixels, clamped to
    /// the image): a slice of the next chip's footprint, fetched while this chip is sampled, as
    /// chips lie at scattered places and a steep row walk reads a new image row at every sample,
    /// which the hardware prefetcher does not follow.
    #[inline(always)]
    fn prefetch_square(&self, centre: [f64; 2], radius: f64, rows: std::ops::Range<usize>) {
        #[cfg(target_arch = "x86_64")]
        {
            let clamp = |x: f64, hi: usize| (x.max(0.0) as usize).min(hi - 1);
            let (v0, u0, u1) = (centre[1] - radius, clamp(centre[0] - radius, self.width), clamp(centre[0] + radius, self.width));
            let line = 64 / std::mem::size_of::<T>();
            for r in rows {
                let v = v0 + r as f64;
                if v < 0.0 || v >= self.height as f64 {
                    continue;
                }
                let start = (v as usize * self.width + u0) * self.channels;
                let end = (v as usize * self.width + u1 + 1) * self.channels;
                for q in (start..end).step_by(line) {
                    // SAFETY: a prefetch only hints the cache; `q < end <= data.len()`.
                    unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T1 }>(self.data.as_ptr().add(q) as *const i8) };
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (centre, radius, rows);
    }

    /// One chip row for any channel count.
    fn row_any(&self, line: RowLine, out: &mut [f32], ok: &mut [bool]) {
        let ch = self.channels;
        let all_inside = self.row_inside(line, ok.len());
        for (j, (px, flag)) in out.chunks_exact_mut(ch).zip(ok.iter_mut()).enumerate() {
            let u = line.u0 + j as f64 * line.du;
            let v = line.v0 + j as f64 * line.dv;
            if !(all_inside || self.inside(u, v)) {
                px.fill(0.0);
                *flag = false;
                continue;
            }
            let (p, fu, fv) = self.cell(u, v);
            let top = &self.data[p..p + self.right + ch];
            let bottom = &self.data[p + self.down..p + self.down + self.right + ch];
            for c in 0..ch {
                let (a, b) = (top[c].to_f32(), top[self.right + c].to_f32());
                let (d, e) = (bottom[c].to_f32(), bottom[self.right + c].to_f32());
                let t = a + fu * (b - a);
                let s = d + fu * (e - d);
                px[c] = t + fv * (s - t);
            }
            *flag = true;
        }
    }

    #[inline(always)]
    fn row_inside(&self, line: RowLine, n: usize) -> bool {
        let last = (n - 1) as f64;
        self.inside(line.u0, line.v0) && self.inside(line.u0 + last * line.du, line.v0 + last * line.dv)
    }

    fn row_dispatch(&self, line: RowLine, out: &mut [f32], ok: &mut [bool]) {
        match self.channels {
            1 => self.row_fixed::<1>(line, out, ok),
            3 => self.row_fixed::<3>(line, out, ok),
            4 => self.row_fixed::<4>(line, out, ok),
            _ => self.row_any(line, out, ok),
        }
    }
}

/// Fill `buf` with `value` and view it as initialised.
fn init<V: Copy>(buf: &mut [MaybeUninit<V>], value: V) -> &mut [V] {
    buf.fill(MaybeUninit::new(value));
    // SAFETY: every element was written just above; `MaybeUninit<V>` has the layout of `V`.
    unsafe { &mut *(buf as *mut [MaybeUninit<V>] as *mut [V]) }
}

fn check_inputs(centers: &[[f64; 2]], yaws: &[f64], size: usize, scale: f64) -> Result<()> {
    if yaws.len() != centers.len() {
        return Err(BevlocError::shape("yaws", format!("(B,) with B = {} (rows of centers)", centers.len()), fmt_shape(&[yaws.len()])));
    }
    if size == 0 {
        return Err(BevlocError::value("size", "chip size must be >= 1 pixel, got 0"));
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(BevlocError::value("scale", format!("must be finite and > 0 (map pixels per chip pixel), got {scale}")));
    }
    if let Some((k, c)) = centers.iter().enumerate().find(|(_, c)| !(c[0].is_finite() && c[1].is_finite())) {
        return Err(BevlocError::value("centers", format!("row {k} is not finite: ({}, {})", c[0], c[1])));
    }
    if let Some((k, y)) = yaws.iter().enumerate().find(|(_, y)| !y.is_finite()) {
        return Err(BevlocError::value("yaws", format!("element {k} is not finite: {y}")));
    }
    Ok(())
}

/// Sample `B = centers.len()` chips of `size x size` pixels (layout in the module docs).
///
/// * `centers[b]`: chip centre `(u, v)` in image pixels (pixel centres at integers).
/// * `yaws[b]`: heading in radians, counter-clockwise from east (image +u).
/// * `scale`: map pixels per chip pixel (1 = native resolution, 2 = twice the footprint).
///
/// Samples whose bilinear footprint leaves the image are 0 with `valid = false`.
pub fn extract_chips<T: Lanes>(image: &ImageView<'_, T>, centers: &[[f64; 2]], yaws: &[f64], size: usize, scale: f64) -> Result<Chips> {
    check_inputs(centers, yaws, size, scale)?;
    let (batch, ch) = (centers.len(), image.channels());
    let too_big = || BevlocError::value("size", format!("{batch} chips of {size} x {size} x {ch} do not fit in memory"));
    let samples = batch.checked_mul(size).and_then(|n| n.checked_mul(size)).ok_or_else(too_big)?;
    let total = samples.checked_mul(ch).filter(|&n| n <= isize::MAX as usize / 4).ok_or_else(too_big)?;
    // Not zeroed up front: a zeroed 10 MB batch costs a serial memset (or page clearing) in the
    // calling thread before the parallel part starts. Each task zeroes its own rows instead
    // (in cache, just before they are written) and the tasks tile both buffers.
    let mut data: Vec<f32> = Vec::with_capacity(total);
    let mut valid: Vec<bool> = Vec::with_capacity(samples);
    if samples > 0 {
        let sampler = Sampler::new(image);
        let half = size as f64 / 2.0;
        let min_rows = (4096 / (size * ch)).max(1);
        // Half the diagonal of a chip, in map pixels (every sample lies within it of the centre),
        // at most the image's larger side: only that much of a footprint can be in the image.
        let reach = ((half * scale * std::f64::consts::SQRT_2).ceil() + 1.0).min(image.width().max(image.height()) as f64) as usize;
        let (cells, flags) = (&mut data.spare_capacity_mut()[..total], &mut valid.spare_capacity_mut()[..samples]);
        parallel::install("extract_chips", || {
            cells
                .par_chunks_mut(size * ch)
                .zip(flags.par_chunks_mut(size))
                .enumerate()
                .with_min_len(min_rows)
                .for_each(|(r, (out, ok))| {
                    let (out, ok) = (init(out, 0.0), init(ok, false));
                    let (b, i) = (r / size, r % size);
                    let (sin, cos) = yaws[b].sin_cos();
                    let x = (i as f64 + 0.5 - half) * scale;
                    let y0 = (0.5 - half) * scale;
                    // world offset R(yaw) [x, y]; u grows east, v grows south.
                    let line = RowLine {
                        u0: centers[b][0] + cos * x - sin * y0,
                        v0: centers[b][1] - (sin * x + cos * y0),
                        du: -sin * scale,
                        dv: -cos * scale,
                    };
                    if let Some(next) = centers.get(b + 1) {
                        // row i fetches its share of the next chip's footprint (2 reach + 1 rows)
                        let span = 2 * reach + 1;
                        sampler.prefetch_square(*next, reach as f64, i * span / size..(i + 1) * span / size);
                    }
                    sampler.row_dispatch(line, out, ok);
                });
            Ok(())
        })?;
        // SAFETY: the capacities are `total` and `samples`, and the tasks above initialised every
        // element (`init` on chunks that tile both buffers); on a panic `install` returned an
        // error above and both vectors are dropped empty.
        unsafe {
            data.set_len(total);
            valid.set_len(samples);
        }
    }
    Ok(Chips { data, valid, batch, size, channels: ch })
}

/// One chip: the map around `center` rotated into the heading `yaw` (`extract_chips` with B = 1).
pub fn rotate_crop<T: Lanes>(image: &ImageView<'_, T>, center: [f64; 2], yaw: f64, size: usize) -> Result<Chips> {
    extract_chips(image, &[center], &[yaw], size, 1.0)
}
