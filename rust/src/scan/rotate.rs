//! Rotating a BEV template about its centre, OrienterNet-style: the multiples of 90 degrees are
//! exact index permutations and only the residual angle in (-45, 45] degrees is interpolated.
//!
//! The template `(C, h, w)` is first placed at the centre of a square `S x S` canvas (`S >= h, w`,
//! same parity so the centres coincide). A rotation by `yaw` (CCW, axis 0 -> axis 1) gives
//! `out[c + d] = in[c + R(-yaw) d]` with `c = (S - 1) / 2` the canvas centre and `d` the index
//! offset from it: a template whose axis 0 (forward) points along the target's axis 1 (north)
//! is the template rotated by +90 degrees.
//!
//! Interpolation is mask-normalised: the rotated weight is the bilinear interpolation of the mask
//! (samples outside the canvas weigh 0) and the rotated feature is the bilinear interpolation of
//! `mask * feature` divided by that weight, so invalid cells never bleed into valid ones.

use std::f64::consts::FRAC_PI_2;

/// Residual angles below this (rad) are treated as zero: a pure index permutation.
const EXACT_EPS: f64 = 1e-9;

/// A rotated template on its square canvas.
#[derive(Debug, Clone)]
pub struct Rotated {
    /// Canvas side `S`.
    pub side: usize,
    /// Mask-normalised features, `(C, S, S)` row-major; 0 where `weight == 0`.
    pub features: Vec<f32>,
    /// Validity weight in `[0, 1]`, `(S, S)`.
    pub weight: Vec<f32>,
}

/// Split `yaw` (rad) into `k` quarter turns and a residual in `(-pi/4, pi/4]`:
/// `yaw = k * pi/2 + residual`, `k` taken modulo 4 (in `0..4`).
pub fn split_yaw(yaw: f64) -> (usize, f64) {
    let k = (yaw / FRAC_PI_2 - 0.5).ceil();
    let mut residual = yaw - k * FRAC_PI_2;
    if residual.abs() < EXACT_EPS {
        residual = 0.0;
    }
    (k.rem_euclid(4.0) as usize, residual)
}

/// Rotate `features (C, h, w)` with `mask (h, w)` by `yaw` (rad, CCW) onto an `S x S` canvas.
/// Shapes and parity must have been validated by the caller (`S >= h, w`, `S - h` and `S - w`
/// even); masks are weights in `[0, 1]`, features may hold anything where the mask is 0.
pub fn rotate_template(features: &[f32], mask: &[f32], c: usize, h: usize, w: usize, side: usize, yaw: f64) -> Rotated {
    Canvas::new(features, mask, c, h, w, side).rotate(yaw)
}

/// A template placed on its square canvas as weighted features `m·f` and weights `m`: the same
/// for every yaw of a scan, so it is built once and rotated per yaw.
#[derive(Debug, Clone)]
pub struct Canvas {
    c: usize,
    s: usize,
    mf: Vec<f32>,
    m: Vec<f32>,
}

impl Canvas {
    /// Place `features (C, h, w)` with `mask (h, w)` at the centre of an `S x S` canvas (same
    /// preconditions as [`rotate_template`]).
    pub fn new(features: &[f32], mask: &[f32], c: usize, h: usize, w: usize, side: usize) -> Self {
        let s = side;
        let (oi, oj) = ((s - h) / 2, (s - w) / 2);
        let mut mf = vec![0.0f32; c * s * s];
        let mut m = vec![0.0f32; s * s];
        for i in 0..h {
            for j in 0..w {
                let wt = mask[i * w + j];
                if wt <= 0.0 {
                    continue;
                }
                let dst = (i + oi) * s + (j + oj);
                m[dst] = wt;
                for ch in 0..c {
                    mf[ch * s * s + dst] = wt * features[ch * h * w + i * w + j];
                }
            }
        }
        Self { c, s, mf, m }
    }

    /// The canvas rotated by `yaw` (rad, CCW): the residual angle interpolated, the quarter
    /// turns as an index permutation, then normalised (`features = (m f) / m` where `m > 0`).
    ///
    /// Each output cell is computed once, where it ends up: `k` quarter turns
    /// (`out[i][j] = in[j][S - 1 - i]` each) bring the residual rotation's cell `q^k(i, j)` to
    /// `(i, j)`, so that cell's bilinear sum is evaluated directly, with the same operations in
    /// the same order as rotating first and permuting after.
    pub fn rotate(&self, yaw: f64) -> Rotated {
        // A fixed-size accumulator for the common channel counts (colour, colour + 1), so the
        // per-channel loops unroll.
        match self.c {
            1 => self.rotate_with(yaw, [0.0f32; 1]),
            3 => self.rotate_with(yaw, [0.0f32; 3]),
            4 => self.rotate_with(yaw, [0.0f32; 4]),
            c => self.rotate_with(yaw, vec![0.0f32; c]),
        }
    }

    /// [`Self::rotate`] with `acc` (`C` values) as the per-cell channel accumulator.
    #[inline(always)]
    fn rotate_with<A: AsMut<[f32]>>(&self, yaw: f64, mut acc: A) -> Rotated {
        let acc = acc.as_mut();
        let (c, s) = (self.c, self.s);
        let n = s * s;
        let (k, residual) = split_yaw(yaw);
        let ctr = (s as f64 - 1.0) / 2.0;
        let (sn, cs) = residual.sin_cos();
        let mut features = vec![0.0f32; c * n];
        let mut weight = vec![0.0f32; n];
        for i in 0..s {
            for j in 0..s {
                let (a, b) = match k {
                    0 => (i, j),
                    1 => (j, s - 1 - i),
                    2 => (s - 1 - i, s - 1 - j),
                    _ => (s - 1 - j, i),
                };
                let dst = i * s + j;
                let wt = if residual == 0.0 {
                    let src = a * s + b;
                    for (ch, v) in acc.iter_mut().enumerate() {
                        *v = self.mf[ch * n + src];
                    }
                    self.m[src]
                } else {
                    self.bilinear(a, b, ctr, sn, cs, acc)
                };
                weight[dst] = wt;
                // `wt > 0` fails for 0 and NaN alike; features stay 0 there.
                if wt > 0.0 {
                    for (ch, v) in acc.iter().enumerate() {
                        features[ch * n + dst] = *v / wt;
                    }
                }
            }
        }
        Rotated { side: s, features, weight }
    }

    /// The residual rotation's cell `(a, b)`: the bilinear sums of `m` (returned) and of each
    /// channel of `m f` (into `acc`) at the source point `centre + R(-angle) (a, b) - centre`;
    /// taps outside the canvas, or of weight exactly 0, are skipped.
    #[inline(always)]
    fn bilinear(&self, a: usize, b: usize, ctr: f64, sn: f64, cs: f64, acc: &mut [f32]) -> f32 {
        let (s, n) = (self.s, self.s * self.s);
        let (di, dj) = (a as f64 - ctr, b as f64 - ctr);
        let si = ctr + cs * di + sn * dj;
        let sj = ctr - sn * di + cs * dj;
        let (i0, j0) = (floor_i64(si), floor_i64(sj));
        let (fi, fj) = ((si - i0 as f64) as f32, (sj - j0 as f64) as f32);
        let taps = [
            (i0, j0, (1.0 - fi) * (1.0 - fj)),
            (i0, j0 + 1, (1.0 - fi) * fj),
            (i0 + 1, j0, fi * (1.0 - fj)),
            (i0 + 1, j0 + 1, fi * fj),
        ];
        acc.iter_mut().for_each(|v| *v = 0.0);
        let mut acc_m = 0.0f32;
        // all four taps on the canvas (most cells): no per-tap bounds tests
        let inside = i0 >= 0 && j0 >= 0 && ((i0 + 1) as usize) < s && ((j0 + 1) as usize) < s;
        for (ti, tj, wt) in taps {
            if wt == 0.0 || !(inside || (ti >= 0 && tj >= 0 && (ti as usize) < s && (tj as usize) < s)) {
                continue;
            }
            let src = ti as usize * s + tj as usize;
            let m = self.m[src];
            if m == 0.0 {
                // `mf` is 0 wherever `m` is (placement writes both only where the mask is > 0)
                continue;
            }
            acc_m += wt * m;
            for (ch, v) in acc.iter_mut().enumerate() {
                *v += wt * self.mf[ch * n + src];
            }
        }
        acc_m
    }
}

/// `x.floor() as i64` for `|x| < 2^52`, inlined: the baseline x86-64 target has no rounding
/// instruction, so `f64::floor` is a libm call (a fifth of the rotation's time).
#[inline(always)]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::PI;

    /// The definition (the implementation before the one-pass `Canvas::rotate`): the same
    /// placement, then the residual rotated bilinearly into new planes, the quarter turns as
    /// copies, then the normalisation.
    fn rotate_reference(features: &[f32], mask: &[f32], c: usize, h: usize, w: usize, side: usize, yaw: f64) -> Rotated {
        let s = side;
        let Canvas { mut mf, mut m, .. } = Canvas::new(features, mask, c, h, w, side);
        let (k, residual) = split_yaw(yaw);
        if residual != 0.0 {
            let (mf2, m2) = rotate_bilinear(&mf, &m, c, s, residual);
            mf = mf2;
            m = m2;
        }
        for _ in 0..k {
            mf = rot90_stack(&mf, c, s);
            m = rot90_stack(&m, 1, s);
        }
        // Normalise: features = (m f) / m where the weight is positive.
        let mut feats = mf;
        for ch in 0..c {
            let plane = &mut feats[ch * s * s..(ch + 1) * s * s];
            for (v, &wt) in plane.iter_mut().zip(&m) {
                *v = if wt > 0.0 { *v / wt } else { 0.0 };
            }
        }
        Rotated { side: s, features: feats, weight: m }
    }

    /// One exact CCW quarter turn of each `S x S` plane: `out[i][j] = in[j][S - 1 - i]`.
    fn rot90_stack(a: &[f32], planes: usize, s: usize) -> Vec<f32> {
        let mut out = vec![0.0f32; a.len()];
        for p in 0..planes {
            let src = &a[p * s * s..(p + 1) * s * s];
            let dst = &mut out[p * s * s..(p + 1) * s * s];
            for i in 0..s {
                for j in 0..s {
                    dst[i * s + j] = src[j * s + (s - 1 - i)];
                }
            }
        }
        out
    }

    /// Bilinear CCW rotation by `angle` of weighted features `mf (C, S, S)` and weights `m (S, S)`
    /// about the canvas centre; samples outside the canvas are 0.
    fn rotate_bilinear(mf: &[f32], m: &[f32], c: usize, s: usize, angle: f64) -> (Vec<f32>, Vec<f32>) {
        let ctr = (s as f64 - 1.0) / 2.0;
        let (sn, cs) = angle.sin_cos();
        let mut out_mf = vec![0.0f32; mf.len()];
        let mut out_m = vec![0.0f32; m.len()];
        let at = |i: i64, j: i64| -> Option<usize> {
            if i >= 0 && j >= 0 && (i as usize) < s && (j as usize) < s {
                Some(i as usize * s + j as usize)
            } else {
                None
            }
        };
        for i in 0..s {
            for j in 0..s {
                let (di, dj) = (i as f64 - ctr, j as f64 - ctr);
                // Source = centre + R(-angle) d.
                let si = ctr + cs * di + sn * dj;
                let sj = ctr - sn * di + cs * dj;
                let (i0, j0) = (floor_i64(si), floor_i64(sj));
                let (fi, fj) = ((si - i0 as f64) as f32, (sj - j0 as f64) as f32);
                let taps = [
                    (i0, j0, (1.0 - fi) * (1.0 - fj)),
                    (i0, j0 + 1, (1.0 - fi) * fj),
                    (i0 + 1, j0, fi * (1.0 - fj)),
                    (i0 + 1, j0 + 1, fi * fj),
                ];
                let dst = i * s + j;
                let mut acc_m = 0.0f32;
                for &(ti, tj, wt) in &taps {
                    if wt == 0.0 {
                        continue;
                    }
                    if let Some(src) = at(ti, tj) {
                        acc_m += wt * m[src];
                        for ch in 0..c {
                            out_mf[ch * s * s + dst] += wt * mf[ch * s * s + src];
                        }
                    }
                }
                out_m[dst] = acc_m;
            }
        }
        (out_mf, out_m)
    }


    #[test]
    fn one_pass_rotation_equals_the_definition_bit_for_bit() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        for trial in 0..300 {
            let c = rng.random_range(1..5);
            let (h, w) = (rng.random_range(1..14), rng.random_range(1..14));
            let side = h.max(w) + 2 * rng.random_range(0..3);
            if (side - h) % 2 == 1 || (side - w) % 2 == 1 {
                continue; // h and w of different parity: no canvas centres both
            }
            let f: Vec<f32> = (0..c * h * w).map(|_| rng.random_range(-2.0..2.0)).collect();
            let m: Vec<f32> = (0..h * w).map(|_| match rng.random_range(0..4) { 0 => 0.0, 1 => 1.0, _ => rng.random_range(0.0..1.0) }).collect();
            let yaw = match trial % 3 {
                0 => rng.random_range(-7.0..7.0),
                1 => FRAC_PI_2 * rng.random_range(-4..=4) as f64,
                _ => FRAC_PI_2 * rng.random_range(-4..=4) as f64 + rng.random_range(-0.1..0.1),
            };
            let (got, want) = (rotate_template(&f, &m, c, h, w, side, yaw), rotate_reference(&f, &m, c, h, w, side, yaw));
            assert_eq!(got.side, want.side);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got.weight), bits(&want.weight), "trial {trial}: weights, yaw {yaw}");
            assert_eq!(bits(&got.features), bits(&want.features), "trial {trial}: features, yaw {yaw}");
        }
    }

    #[test]
    fn split_yaw_covers_the_quadrants() {
        assert_eq!(split_yaw(0.0), (0, 0.0));
        assert_eq!(split_yaw(FRAC_PI_2), (1, 0.0));
        assert_eq!(split_yaw(-FRAC_PI_2), (3, 0.0));
        assert_eq!(split_yaw(PI), (2, 0.0));
        let (k, r) = split_yaw(PI / 4.0);
        assert_eq!(k, 0);
        assert!((r - PI / 4.0).abs() < 1e-12);
        let (k, r) = split_yaw(-PI / 4.0);
        assert_eq!(k, 3);
        assert!((r - PI / 4.0).abs() < 1e-12);
        let (k, r) = split_yaw(100f64.to_radians());
        assert_eq!(k, 1);
        assert!((r - 10f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn quarter_turn_sends_forward_to_north() {
        // A 5x5 template with a single hot cell ahead of the centre (+x, axis 0).
        let mut f = vec![0.0f32; 25];
        f[4 * 5 + 2] = 1.0;
        let m = vec![1.0f32; 25];
        let r = rotate_template(&f, &m, 1, 5, 5, 5, FRAC_PI_2);
        // After +90 deg the hot cell points along +y (axis 1): index (2, 4).
        assert_eq!(r.features[2 * 5 + 4], 1.0);
        assert_eq!(r.features.iter().filter(|&&v| v != 0.0).count(), 1);
        assert!(r.weight.iter().all(|&v| v == 1.0));
    }

    #[test]
    fn small_rotations_stay_close_and_full_turns_are_exact() {
        let (c, s) = (2usize, 7usize);
        let f: Vec<f32> = (0..c * s * s).map(|i| (i as f32 * 0.37).sin()).collect();
        let m = vec![1.0f32; s * s];
        let r0 = rotate_template(&f, &m, c, s, s, s, 2.0 * PI);
        assert_eq!(r0.features, f);
        let r = rotate_template(&f, &m, c, s, s, s, 1e-4);
        let centre = (s / 2) * s + s / 2;
        assert!((r.features[centre] - f[centre]).abs() < 1e-3);
    }

    #[test]
    fn template_is_centred_on_a_larger_canvas() {
        let f = vec![2.0f32; 3 * 5];
        let m = vec![1.0f32; 3 * 5];
        let r = rotate_template(&f, &m, 1, 3, 5, 7, 0.0);
        assert_eq!(r.weight.iter().filter(|&&v| v > 0.0).count(), 15);
        assert_eq!(r.weight[2 * 7 + 1], 1.0);
        assert_eq!(r.weight[7 + 1], 0.0);
        assert_eq!(r.features[3 * 7 + 3], 2.0);
    }
}
