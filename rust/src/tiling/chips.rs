//! Rotated, scaled chips sampled bilinearly at (u, v, yaw): the layout is documented in the
//! module root (`tiling`). Parallel over all chip rows of the batch, so one large chip and many
//! small ones both keep every thread busy.

use rayon::prelude::*;

use super::image::{ImageView, Sample};
use crate::error::{fmt_shape, BevlocError, Result};
use crate::parallel;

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

impl<'a, T: Sample> Sampler<'a, T> {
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

    /// Bilinear sample at an in-bounds `(u, v)` into `out[..ch]`. `ch` is passed (not read from
    /// `self`) so that callers with a literal channel count get a specialised loop.
    #[inline(always)]
    fn bilinear(&self, u: f64, v: f64, out: &mut [f32], ch: usize) {
        // Clamp the cell so that u = W - 1 uses cell W - 2 with weight 1 on its right column.
        let iu = (u as usize).min(self.width.saturating_sub(2));
        let iv = (v as usize).min(self.height.saturating_sub(2));
        let fu = (u - iu as f64) as f32;
        let fv = (v - iv as f64) as f32;
        let p = (iv * self.width + iu) * self.channels;
        let top = &self.data[p..p + self.right + ch];
        let bottom = &self.data[p + self.down..p + self.down + self.right + ch];
        let out = &mut out[..ch];
        for c in 0..ch {
            let a = top[c].to_f32();
            let b = top[self.right + c].to_f32();
            let d = bottom[c].to_f32();
            let e = bottom[self.right + c].to_f32();
            let t = a + fu * (b - a);
            let s = d + fu * (e - d);
            out[c] = t + fv * (s - t);
        }
    }

    /// Fill one chip row (`out`: `S * ch` values, `ok`: `S` flags).
    #[inline(always)]
    fn row(&self, line: RowLine, out: &mut [f32], ok: &mut [bool], ch: usize) {
        let n = ok.len();
        let last = (n - 1) as f64;
        let all_inside = self.inside(line.u0, line.v0) && self.inside(line.u0 + last * line.du, line.v0 + last * line.dv);
        for (j, (px, flag)) in out.chunks_exact_mut(ch).zip(ok.iter_mut()).enumerate() {
            let u = line.u0 + j as f64 * line.du;
            let v = line.v0 + j as f64 * line.dv;
            // A segment with both ends in the (convex) valid rectangle lies inside it.
            if all_inside || self.inside(u, v) {
                self.bilinear(u, v, px, ch);
                *flag = true;
            } else {
                px.fill(0.0);
                *flag = false;
            }
        }
    }

    fn row_dispatch(&self, line: RowLine, out: &mut [f32], ok: &mut [bool]) {
        match self.channels {
            1 => self.row(line, out, ok, 1),
            3 => self.row(line, out, ok, 3),
            4 => self.row(line, out, ok, 4),
            ch => self.row(line, out, ok, ch),
        }
    }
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
pub fn extract_chips<T: Sample>(image: &ImageView<'_, T>, centers: &[[f64; 2]], yaws: &[f64], size: usize, scale: f64) -> Result<Chips> {
    check_inputs(centers, yaws, size, scale)?;
    let (batch, ch) = (centers.len(), image.channels());
    let too_big = || BevlocError::value("size", format!("{batch} chips of {size} x {size} x {ch} do not fit in memory"));
    let samples = batch.checked_mul(size).and_then(|n| n.checked_mul(size)).ok_or_else(too_big)?;
    let total = samples.checked_mul(ch).filter(|&n| n <= isize::MAX as usize / 4).ok_or_else(too_big)?;
    let mut data = vec![0f32; total];
    let mut valid = vec![false; samples];
    if samples > 0 {
        let sampler = Sampler::new(image);
        let half = size as f64 / 2.0;
        let min_rows = (4096 / (size * ch)).max(1);
        parallel::install("extract_chips", || {
            data.par_chunks_mut(size * ch)
                .zip(valid.par_chunks_mut(size))
                .enumerate()
                .with_min_len(min_rows)
                .for_each(|(r, (out, ok))| {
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
                    sampler.row_dispatch(line, out, ok);
                });
            Ok(())
        })?;
    }
    Ok(Chips { data, valid, batch, size, channels: ch })
}

/// One chip: the map around `center` rotated into the heading `yaw` (`extract_chips` with B = 1).
pub fn rotate_crop<T: Sample>(image: &ImageView<'_, T>, center: [f64; 2], yaw: f64, size: usize) -> Result<Chips> {
    extract_chips(image, &[center], &[yaw], size, 1.0)
}
