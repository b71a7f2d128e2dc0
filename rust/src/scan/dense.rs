//! Dense mode: a BEV template correlated with a map-aligned raster at every offset and yaw.
//!
//! For every yaw the template and its mask are rotated onto an `S x S` canvas ([`rotate`]); for
//! every offset `(u, v)` with the canvas inside the target (`0 <= u <= H - S`, `0 <= v <= W - S`;
//! the canvas centre then sits on target index `(u + (S-1)/2, v + (S-1)/2)`) the overlap weights
//! are `w_p = a_p * m_{p+(u,v)}` (rotated template weight times target mask) and
//! `n = sum_p w_p`. With per-channel weighted moments over the overlap,
//!
//! * `Ncc`: `sum_c cov_c / sqrt(sum_c var_t,c * sum_c var_x,c)` — the normalised cross-correlation
//!   of the per-channel-centred feature vectors (means and variances of each channel taken over
//!   the overlap, normalised by `n`); a side that is flat over the overlap (variance below `1e-4`
//!   of its second moment) scores 0;
//! * `Dot`: `sum_p w_p <t_p, x_{p+(u,v)}> / n`, the masked mean dot product.
//!
//! Offsets whose overlap `n` is below `min_overlap * sum_p a_p` (relative tolerance `1e-4`)
//! score `-inf`. Two implementations give the same numbers: FFT correlation (`3C + 6` real FFTs
//! per yaw, f32) and a direct sliding window (f64 sums); [`Method::Auto`] picks the cheaper.
//!
//! [`rotate`]: super::rotate

use rayon::prelude::*;

use super::fft2::{fast_len, Cpx, Fft2, Real};
use super::rotate::{Canvas, Rotated};
use crate::error::{fmt_shape, BevlocError, Result};

/// Relative tolerance of the overlap threshold (FFT sums carry ~1e-6 relative rounding).
const OVERLAP_TOL: f64 = 1e-4;
/// A side whose overlap variance is below this fraction of its second moment is flat.
const FLAT_REL: f64 = 1e-4;

/// The score normalisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Normalize {
    /// Masked normalised cross-correlation, in `[-1, 1]`.
    Ncc,
    /// Masked mean of the per-cell dot product.
    Dot,
}

/// Which implementation computes the scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The cheaper of the two by an operation count.
    Auto,
    /// FFT correlation.
    Fft,
    /// Direct sliding window.
    Direct,
}

/// Options of [`dense_scan`].
#[derive(Debug, Clone, Copy)]
pub struct ScanParams {
    pub normalize: Normalize,
    /// Minimum overlap, as a fraction of the rotated template's total weight, in `(0, 1]`.
    pub min_overlap: f64,
    /// Canvas side `S`; `None` = `max(h, w)`. Must be `>= max(h, w)` with `S - h`, `S - w` even.
    /// Content farther than `S/2` from the centre is cut off by non-quarter-turn rotations.
    pub canvas: Option<usize>,
    pub method: Method,
}

impl Default for ScanParams {
    fn default() -> Self {
        Self { normalize: Normalize::Ncc, min_overlap: 0.5, canvas: None, method: Method::Auto }
    }
}

/// The score volume of [`dense_scan`].
#[derive(Debug, Clone)]
pub struct DenseScan {
    /// `(R, U, V)` row-major, `U = H - S + 1`, `V = W - S + 1`.
    pub scores: Vec<f32>,
    pub shape: [usize; 3],
    /// Canvas side `S`.
    pub side: usize,
    /// The implementation that ran.
    pub method: Method,
}

/// Scan `template (C, h, w)` with `template_mask (h, w)` over `target (C, H, W)` with
/// `target_mask (H, W)` for every yaw in `yaws` (rad, CCW). Masks are weights in `[0, 1]`;
/// feature values where the mask is 0 are ignored (they may be NaN).
#[allow(clippy::too_many_arguments)]
pub fn dense_scan(
    template: &[f32],
    tshape: [usize; 3],
    template_mask: &[f32],
    target: &[f32],
    xshape: [usize; 3],
    target_mask: &[f32],
    yaws: &[f64],
    params: &ScanParams,
) -> Result<DenseScan> {
    let [c, h, w] = tshape;
    let [c2, hh, ww] = xshape;
    if c == 0 || h == 0 || w == 0 {
        return Err(BevlocError::empty("template"));
    }
    if c2 == 0 || hh == 0 || ww == 0 {
        return Err(BevlocError::empty("target"));
    }
    if yaws.is_empty() {
        return Err(BevlocError::empty("yaws"));
    }
    if c2 != c {
        return Err(BevlocError::shape("target", format!("({c}, H, W) (channels of template)"), fmt_shape(&xshape)));
    }
    check_len("template", template.len(), c * h * w)?;
    check_len("template_mask", template_mask.len(), h * w)?;
    check_len("target", target.len(), c * hh * ww)?;
    check_len("target_mask", target_mask.len(), hh * ww)?;
    if !(params.min_overlap > 0.0 && params.min_overlap <= 1.0) {
        return Err(BevlocError::value("min_overlap", format!("must be in (0, 1], got {}", params.min_overlap)));
    }
    let side = params.canvas.unwrap_or(h.max(w));
    if side < h.max(w) || !(side - h).is_multiple_of(2) || !(side - w).is_multiple_of(2) {
        return Err(BevlocError::value(
            "canvas",
            format!("must be >= max(h, w) = {} with canvas - h and canvas - w even (template {h}x{w}), got {side}", h.max(w)),
        ));
    }
    if hh < side || ww < side {
        return Err(BevlocError::shape("target", format!("({c}, H >= {side}, W >= {side}) (at least the canvas)"), fmt_shape(&xshape)));
    }
    if let Some(i) = yaws.iter().position(|y| !y.is_finite()) {
        return Err(BevlocError::value("yaws", format!("non-finite value {} at index {i}", yaws[i])));
    }
    check_mask("template_mask", template_mask, w)?;
    check_mask("target_mask", target_mask, ww)?;
    if template_mask.iter().all(|&m| m == 0.0) {
        return Err(BevlocError::value("template_mask", "no valid cell (all weights are 0)"));
    }
    check_features("template", template, template_mask, h, w)?;
    check_features("target", target, target_mask, hh, ww)?;

    let centre = params.normalize == Normalize::Ncc;
    let tmpl = prepare(template, template_mask, c, h * w, centre);
    let targ = prepare(target, target_mask, c, hh * ww, centre);
    let (u, v) = (hh - side + 1, ww - side + 1);
    let method = match params.method {
        Method::Auto => choose(c, side, hh, ww, u, v),
        m => m,
    };
    let canvas = Canvas::new(&tmpl, template_mask, c, h, w, side);
    let job = Job { c, side, hh, ww, u, v, canvas, targ: &targ, tgmask: target_mask, params };
    let scores = crate::parallel::install("dense_scan", || match method {
        Method::Fft => Ok(job.fft(yaws)),
        _ => Ok(job.direct(yaws)),
    })?;
    Ok(DenseScan { scores, shape: [yaws.len(), u, v], side, method })
}

fn check_len(arg: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(BevlocError::shape(arg, format!("{want} elements"), format!("{got} elements")));
    }
    Ok(())
}

fn check_mask(arg: &str, m: &[f32], w: usize) -> Result<()> {
    if let Some(k) = m.iter().position(|v| !(*v >= 0.0 && *v <= 1.0)) {
        return Err(BevlocError::value(arg, format!("weights must be in [0, 1], got {} at ({}, {})", m[k], k / w, k % w)));
    }
    Ok(())
}

fn check_features(arg: &str, f: &[f32], m: &[f32], h: usize, w: usize) -> Result<()> {
    let plane = h * w;
    if let Some(k) = f.iter().enumerate().position(|(k, v)| !v.is_finite() && m[k % plane] > 0.0) {
        let (ch, p) = (k / plane, k % plane);
        return Err(BevlocError::value(
            arg,
            format!("non-finite value {} at ({ch}, {}, {}) where the mask is > 0", f[k], p / w, p % w),
        ));
    }
    Ok(())
}

/// Zero the features where the mask is 0 and, for NCC, subtract each channel's weighted mean
/// (NCC is invariant to it; it keeps the FFT sums well conditioned).
fn prepare(f: &[f32], m: &[f32], c: usize, plane: usize, centre: bool) -> Vec<f32> {
    let mut out = vec![0.0f32; f.len()];
    let total: f64 = m.iter().map(|&v| v as f64).sum();
    for ch in 0..c {
        let src = &f[ch * plane..(ch + 1) * plane];
        let mean = if centre && total > 0.0 {
            src.iter().zip(m).filter(|(_, &w)| w > 0.0).map(|(&x, &w)| x as f64 * w as f64).sum::<f64>() / total
        } else {
            0.0
        };
        for ((o, &x), &w) in out[ch * plane..(ch + 1) * plane].iter_mut().zip(src).zip(m) {
            *o = if w > 0.0 { (x as f64 - mean) as f32 } else { 0.0 };
        }
    }
    out
}

/// Operation-count model of the two methods per yaw. The relative cost of one direct
/// multiply-add step vs one FFT butterfly unit (1.6) was measured on x86-64 (C = 3, S = 32,
/// H = 64: 216 ms direct vs 11 ms FFT for 9 yaws); direct only wins for a handful of offsets.
fn choose(c: usize, side: usize, hh: usize, ww: usize, u: usize, v: usize) -> Method {
    let (p, q) = (fast_len(hh) as f64, fast_len(ww) as f64);
    let fft = (3 * c + 6) as f64 * p * q * (p * q).log2();
    let direct = (u * v * side * side) as f64 * (2.0 * c as f64 + 2.0) * 1.6;
    if direct < fft {
        Method::Direct
    } else {
        Method::Fft
    }
}

struct Job<'a> {
    c: usize,
    side: usize,
    hh: usize,
    ww: usize,
    u: usize,
    v: usize,
    /// The template on its canvas, rotated per yaw.
    canvas: Canvas,
    targ: &'a [f32],
    tgmask: &'a [f32],
    params: &'a ScanParams,
}

/// Weighted sums over one overlap (all channels summed except the per-channel first moments,
/// which enter as `sum_c st_c sx_c`, `sum_c st_c^2`, `sum_c sx_c^2`).
struct Sums {
    n: f64,
    stt: f64,
    sxx: f64,
    stx: f64,
    st_sx: f64,
    st_st: f64,
    sx_sx: f64,
}

impl<'a> Job<'a> {
    fn rotate(&self, yaw: f64) -> Rotated {
        self.canvas.rotate(yaw)
    }

    fn score(&self, s: &Sums, total: f64) -> f32 {
        if s.n.is_nan() || s.n < self.params.min_overlap * total * (1.0 - OVERLAP_TOL) || s.n <= 0.0 {
            return f32::NEG_INFINITY;
        }
        match self.params.normalize {
            Normalize::Dot => (s.stx / s.n) as f32,
            Normalize::Ncc => {
                let cov = s.stx - s.st_sx / s.n;
                let vt = s.stt - s.st_st / s.n;
                let vx = s.sxx - s.sx_sx / s.n;
                if vt <= FLAT_REL * s.stt || vx <= FLAT_REL * s.sxx || vt <= 0.0 || vx <= 0.0 {
                    0.0
                } else {
                    (cov / (vt * vx).sqrt()).clamp(-1.0, 1.0) as f32
                }
            }
        }
    }

    /// Direct sliding window, parallel over (yaw, output row).
    fn direct(&self, yaws: &[f64]) -> Vec<f32> {
        let (c, s, u, v, ww) = (self.c, self.side, self.u, self.v, self.ww);
        let rots: Vec<Rotated> = yaws.par_iter().map(|&y| self.rotate(y)).collect();
        // Channel-last copies: template (S*S, C), target (H*W, C).
        let tl: Vec<Vec<f32>> = rots.iter().map(|r| channel_last(&r.features, c, s * s)).collect();
        let xl = channel_last(self.targ, c, self.hh * ww);
        let mut out = vec![0.0f32; yaws.len() * u * v];
        out.par_chunks_mut(v).enumerate().for_each(|(row, dst)| {
            let (r, a) = (row / u, row % u);
            let (rot, t) = (&rots[r], &tl[r]);
            let total: f64 = rot.weight.iter().map(|&x| x as f64).sum();
            let (mut st, mut sx) = (vec![0.0f64; c], vec![0.0f64; c]);
            for (b, o) in dst.iter_mut().enumerate() {
                st.iter_mut().for_each(|x| *x = 0.0);
                sx.iter_mut().for_each(|x| *x = 0.0);
                let mut sums = Sums { n: 0.0, stt: 0.0, sxx: 0.0, stx: 0.0, st_sx: 0.0, st_st: 0.0, sx_sx: 0.0 };
                for i in 0..s {
                    for j in 0..s {
                        let at = rot.weight[i * s + j];
                        let px = (a + i) * ww + b + j;
                        let wt = at as f64 * self.tgmask[px] as f64;
                        if wt == 0.0 {
                            continue;
                        }
                        sums.n += wt;
                        let tp = &t[(i * s + j) * c..(i * s + j + 1) * c];
                        let xp = &xl[px * c..(px + 1) * c];
                        for ch in 0..c {
                            let (tv, xv) = (tp[ch] as f64, xp[ch] as f64);
                            st[ch] += wt * tv;
                            sx[ch] += wt * xv;
                            sums.stt += wt * tv * tv;
                            sums.sxx += wt * xv * xv;
                            sums.stx += wt * tv * xv;
                        }
                    }
                }
                for ch in 0..c {
                    sums.st_sx += st[ch] * sx[ch];
                    sums.st_st += st[ch] * st[ch];
                    sums.sx_sx += sx[ch] * sx[ch];
                }
                *o = self.score(&sums, total);
            }
        });
        out
    }

    /// FFT correlation, parallel over yaws.
    fn fft(&self, yaws: &[f64]) -> Vec<f32> {
        let (c, s, hh, ww, u, v) = (self.c, self.side, self.hh, self.ww, self.u, self.v);
        let plan = Fft2::new(fast_len(hh), fast_len(ww));
        let (p, q, len) = (plan.p, plan.q, plan.spec_len());
        let plane = hh * ww;
        // Target-side spectra: mask, mask*x_c, sum_c mask*x_c^2.
        let mut img_m = vec![0.0 as Real; plane];
        let mut img_x2 = vec![0.0 as Real; plane];
        for k in 0..plane {
            img_m[k] = self.tgmask[k];
            img_x2[k] = (0..c).map(|ch| self.tgmask[k] * self.targ[ch * plane + k].powi(2)).sum();
        }
        let fwd = |img: &[Real], rows: usize, cols: usize| {
            let mut sp = vec![Cpx::default(); len];
            plan.forward_padded(img, rows, cols, &mut sp, &mut plan.scratch());
            sp
        };
        let full = self.tgmask.iter().all(|&m| m == 1.0);
        let ncc = self.params.normalize == Normalize::Ncc;
        // (a target valid everywhere needs no mask spectrum, the dot score no squares)
        let f_m = if full { Vec::new() } else { fwd(&img_m, hh, ww) };
        let f_x2 = if ncc { fwd(&img_x2, hh, ww) } else { Vec::new() };
        let f_mx: Vec<Vec<Cpx>> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let img: Vec<Real> = (0..plane).map(|k| self.tgmask[k] * self.targ[ch * plane + k]).collect();
                fwd(&img, hh, ww)
            })
            .collect();
        // A target valid everywhere (`full`: the robot well inside the map): every valid offset
        // overlaps the whole canvas, so the template-side sums (`n`, `stt`, each channel's `st_c`)
        // are the same at every offset and are summed directly instead of correlated.
        let uv = u * v;
        let mut out = vec![0.0f32; yaws.len() * uv];
        out.par_chunks_mut(uv).zip(yaws.par_iter()).for_each(|(dst, &yaw)| {
            let rot = self.rotate(yaw);
            let a: &[Real] = &rot.weight;
            let feat = |ch: usize, k: usize| rot.features[ch * s * s + k];
            let total: f64 = a.iter().map(|&x| x as f64).sum();
            let mut sc = plan.scratch();
            let mut img = vec![0.0 as Real; s * s];
            let (mut fa, mut fb, mut prod) = (vec![Cpx::default(); len], vec![Cpx::default(); len], vec![Cpx::default(); len]);
            let mut f_stx = vec![Cpx::default(); len];
            let mut buf = vec![0.0 as Real; p * q];
            let mut sx = vec![0.0 as Real; u * q];
            let inv = |spec_a: &[Cpx], spec_b: &[Cpx], prod: &mut Vec<Cpx>, buf: &mut Vec<Real>, sc: &mut _| {
                for ((o, x), y) in prod.iter_mut().zip(spec_a).zip(spec_b) {
                    *o = x.conj() * y;
                }
                plan.inverse_rows(prod, u, buf, sc);
            };
            let window = |buf: &[Real]| -> Vec<f64> {
                let mut wv = vec![0.0f64; uv];
                for i in 0..u {
                    for j in 0..v {
                        wv[i * v + j] = buf[i * q + j] as f64;
                    }
                }
                wv
            };
            // Per offset: n, stt = sum a t^2 (NCC), sxx = sum a x^2 (NCC), and the accumulators
            // (f64) of sum_c st_c sx_c, sum_c st_c^2, sum_c sx_c^2 (NCC).
            let (mut acc_tx, mut acc_tt, mut acc_xx) = (vec![0.0f64; uv], vec![0.0f64; uv], vec![0.0f64; uv]);
            let (n, stt, sxx, st_const) = if full {
                let st_c: Vec<f64> = (0..c).map(|ch| (0..s * s).map(|k| a[k] as f64 * feat(ch, k) as f64).sum()).collect();
                let stt_c: f64 = (0..s * s).map(|k| a[k] as f64 * (0..c).map(|ch| (feat(ch, k) as f64).powi(2)).sum::<f64>()).sum();
                acc_tt.iter_mut().for_each(|x| *x = st_c.iter().map(|t| t * t).sum());
                let sxx = if ncc {
                    plan.forward_padded(a, s, s, &mut fa, &mut sc);
                    inv(&fa, &f_x2, &mut prod, &mut buf, &mut sc);
                    window(&buf)
                } else {
                    vec![0.0; uv]
                };
                (vec![total; uv], vec![stt_c; uv], sxx, Some(st_c))
            } else {
                plan.forward_padded(a, s, s, &mut fa, &mut sc);
                inv(&fa, &f_m, &mut prod, &mut buf, &mut sc);
                let n = window(&buf);
                let (stt, sxx) = if ncc {
                    for k in 0..s * s {
                        img[k] = (0..c).map(|ch| a[k] * feat(ch, k).powi(2)).sum();
                    }
                    plan.forward_padded(&img, s, s, &mut fb, &mut sc);
                    inv(&fb, &f_m, &mut prod, &mut buf, &mut sc);
                    let stt = window(&buf);
                    inv(&fa, &f_x2, &mut prod, &mut buf, &mut sc);
                    (stt, window(&buf))
                } else {
                    (vec![0.0; uv], vec![0.0; uv])
                };
                (n, stt, sxx, None)
            };
            for (ch, f_mx_c) in f_mx.iter().enumerate() {
                for k in 0..s * s {
                    img[k] = a[k] * feat(ch, k);
                }
                plan.forward_padded(&img, s, s, &mut fb, &mut sc);
                for ((o, x), y) in f_stx.iter_mut().zip(&fb).zip(f_mx_c) {
                    *o += x.conj() * y;
                }
                if !ncc {
                    continue;
                }
                // sx_c = sum a m x_c over the overlap; st_c = sum a t_c m (a constant when `full`)
                inv(&fa, f_mx_c, &mut prod, &mut buf, &mut sc);
                sx.copy_from_slice(&buf[..u * q]);
                match &st_const {
                    Some(st_c) => {
                        let t = st_c[ch];
                        for i in 0..u {
                            for j in 0..v {
                                let x = sx[i * q + j] as f64;
                                acc_tx[i * v + j] += t * x;
                                acc_xx[i * v + j] += x * x;
                            }
                        }
                    }
                    None => {
                        inv(&fb, &f_m, &mut prod, &mut buf, &mut sc);
                        for i in 0..u {
                            for j in 0..v {
                                let (t, x) = (buf[i * q + j] as f64, sx[i * q + j] as f64);
                                acc_tx[i * v + j] += t * x;
                                acc_tt[i * v + j] += t * t;
                                acc_xx[i * v + j] += x * x;
                            }
                        }
                    }
                }
            }
            plan.inverse_rows(&mut f_stx, u, &mut buf, &mut sc);
            let stx = window(&buf);
            for k in 0..uv {
                let sums = Sums { n: n[k], stt: stt[k], sxx: sxx[k], stx: stx[k], st_sx: acc_tx[k], st_st: acc_tt[k], sx_sx: acc_xx[k] };
                dst[k] = self.score(&sums, total);
            }
        });
        out
    }
}

fn channel_last(f: &[f32], c: usize, plane: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; f.len()];
    for ch in 0..c {
        for k in 0..plane {
            out[k * c + ch] = f[ch * plane + k];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random(n: usize, rng: &mut rand::rngs::StdRng) -> Vec<f32> {
        (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect()
    }

    #[allow(clippy::too_many_arguments)]
    fn scan(t: &[f32], ts: [usize; 3], tm: &[f32], x: &[f32], xs: [usize; 3], xm: &[f32], yaws: &[f64], p: ScanParams) -> DenseScan {
        dense_scan(t, ts, tm, x, xs, xm, yaws, &p).unwrap()
    }

    /// The direct and the FFT volume, for both normalisations, of a random 3-channel 9 x 9
    /// template (a fifth of its mask 0, the rest random weights) over a random `hh x ww` target
    /// with mask `xm`, at 5 yaws on an 11 x 11 canvas.
    fn direct_and_fft(seed: u64, hh: usize, ww: usize, xm: &[f32], min_overlap: f64) -> Vec<(Normalize, DenseScan, DenseScan)> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let (c, h) = (3usize, 9usize);
        let t = random(c * h * h, &mut rng);
        let x = random(c * hh * ww, &mut rng);
        let tm: Vec<f32> = (0..h * h).map(|_| if rng.random::<f32>() < 0.2 { 0.0 } else { rng.random::<f32>() }).collect();
        let yaws = [0.0, 0.3, -0.7, std::f64::consts::FRAC_PI_2, 2.5];
        [Normalize::Ncc, Normalize::Dot]
            .into_iter()
            .map(|normalize| {
                let base = ScanParams { normalize, min_overlap, canvas: Some(11), method: Method::Direct };
                let d = scan(&t, [c, h, h], &tm, &x, [c, hh, ww], xm, &yaws, base);
                let f = scan(&t, [c, h, h], &tm, &x, [c, hh, ww], xm, &yaws, ScanParams { method: Method::Fft, ..base });
                (normalize, d, f)
            })
            .collect()
    }

    #[test]
    fn fft_matches_direct_with_holes() {
        let (hh, ww) = (20usize, 23usize);
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let mut xm: Vec<f32> = (0..hh * ww).map(|_| if rng.random::<f32>() < 0.2 { 0.0 } else { 1.0 }).collect();
        xm[..9 * ww].iter_mut().for_each(|v| *v = 0.0); // an all-invalid band
        for (normalize, d, f) in direct_and_fft(7, hh, ww, &xm, 0.4) {
            assert_eq!(d.shape, [5, 10, 13]);
            assert!(d.scores[0].is_infinite(), "the invalid band must score -inf");
            let mut finite = 0;
            for (a, b) in d.scores.iter().zip(&f.scores) {
                if a.is_finite() || b.is_finite() {
                    assert!((a - b).abs() < 2e-3, "{normalize:?}: direct {a} vs fft {b}");
                    finite += 1;
                }
            }
            assert!(finite > 100);
        }
    }

    #[test]
    fn fft_matches_direct_on_a_target_valid_everywhere() {
        // the all-valid target takes the FFT path's constant template-side sums
        for (normalize, d, f) in direct_and_fft(11, 21, 18, &[1.0f32; 21 * 18], 0.5) {
            assert_eq!(d.shape, [5, 11, 8]);
            for (a, b) in d.scores.iter().zip(&f.scores) {
                assert!(a.is_finite() && (a - b).abs() < 2e-3, "{normalize:?}: direct {a} vs fft {b}");
            }
        }
    }

    #[test]
    fn finds_a_rotated_cut_out() {
        // A smooth random target; the template is the target seen from (30, 21) at yaw 100 deg:
        // template[c + d] = target[p + R(yaw) d].
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (hh, ww, s) = (56usize, 50usize, 15usize);
        let waves: Vec<[f64; 3]> = (0..12).map(|_| [rng.random::<f64>() * 0.8 - 0.4, rng.random::<f64>() * 0.8 - 0.4, rng.random::<f64>() * 6.0]).collect();
        let field = |i: f64, j: f64| -> f32 { waves.iter().map(|w| (w[0] * i + w[1] * j + w[2]).sin()).sum::<f64>() as f32 };
        let x: Vec<f32> = (0..hh * ww).map(|k| field((k / ww) as f64, (k % ww) as f64)).collect();
        let yaw = 100f64.to_radians();
        let (pi, pj, ctr) = (30.0, 21.0, (s as f64 - 1.0) / 2.0);
        let t: Vec<f32> = (0..s * s)
            .map(|k| {
                let (di, dj) = ((k / s) as f64 - ctr, (k % s) as f64 - ctr);
                field(pi + yaw.cos() * di - yaw.sin() * dj, pj + yaw.sin() * di + yaw.cos() * dj)
            })
            .collect();
        let yaws: Vec<f64> = (0..36).map(|k| (k as f64 * 10.0).to_radians()).collect();
        let r = scan(&t, [1, s, s], &vec![1.0; s * s], &x, [1, hh, ww], &vec![1.0; hh * ww], &yaws, ScanParams::default());
        let best = (0..r.scores.len()).max_by(|&a, &b| r.scores[a].total_cmp(&r.scores[b])).unwrap();
        let [_, u, v] = r.shape;
        assert_eq!((best / (u * v), (best / v) % u, best % v), (10, 30 - 7, 21 - 7));
        assert!(r.scores[best] > 0.99);
    }

    #[test]
    fn bad_inputs_name_the_argument() {
        let t = vec![0.0f32; 2 * 5 * 5];
        let m = vec![1.0f32; 25];
        let x = vec![0.0f32; 2 * 8 * 8];
        let xm = vec![1.0f32; 64];
        let p = ScanParams::default();
        let err = |r: Result<DenseScan>| r.unwrap_err().to_string();
        assert!(err(dense_scan(&t, [2, 5, 5], &m, &x[..64], [1, 8, 8], &xm, &[0.0], &p)).starts_with("target:"));
        assert!(err(dense_scan(&t, [2, 5, 5], &m, &x, [2, 8, 8], &xm, &[], &p)).starts_with("yaws:"));
        assert!(err(dense_scan(&t, [2, 5, 5], &m, &x, [2, 8, 8], &xm, &[0.0], &ScanParams { canvas: Some(6), ..p })).starts_with("canvas:"));
        assert!(err(dense_scan(&t, [2, 5, 5], &m, &x, [2, 8, 8], &xm, &[0.0], &ScanParams { canvas: Some(9), ..p })).starts_with("target:"));
        assert!(err(dense_scan(&t, [2, 5, 5], &m, &x, [2, 8, 8], &xm, &[0.0], &ScanParams { min_overlap: 0.0, ..p })).starts_with("min_overlap:"));
        assert!(err(dense_scan(&t, [2, 5, 5], &[0.0; 25], &x, [2, 8, 8], &xm, &[0.0], &p)).starts_with("template_mask:"));
        let mut bad = m.clone();
        bad[3] = 1.5;
        assert!(err(dense_scan(&t, [2, 5, 5], &bad, &x, [2, 8, 8], &xm, &[0.0], &p)).contains("(0, 3)"));
        let mut nan = t.clone();
        nan[27] = f32::NAN;
        assert!(err(dense_scan(&nan, [2, 5, 5], &m, &x, [2, 8, 8], &xm, &[0.0], &p)).contains("(1, 0, 2)"));
        let mut masked = m.clone();
        masked[2] = 0.0;
        assert!(dense_scan(&nan, [2, 5, 5], &masked, &x, [2, 8, 8], &xm, &[0.0], &p).is_ok(), "NaN under a zero mask is ignored");
    }
}
