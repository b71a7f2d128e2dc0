//! Two-dimensional real FFTs of a fixed size, shared by every thread of a scan.
//!
//! A real `P x Q` image (row-major) becomes a half spectrum of `(Q/2 + 1) x P` complex values
//! stored column-major in frequency (each column of `P` values contiguous), so the second pass is
//! one batched contiguous complex FFT. The inverse undoes both passes and scales by `1 / (P Q)`.

use std::sync::Arc;

use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// Element type of the FFT path.
pub(crate) type Real = f32;
pub(crate) type Cpx = Complex<Real>;

/// Plans for one image size.
pub(crate) struct Fft2 {
    pub p: usize,
    pub q: usize,
    /// `Q / 2 + 1`, the number of stored frequency columns.
    pub qh: usize,
    r2c: Arc<dyn RealToComplex<Real>>,
    c2r: Arc<dyn ComplexToReal<Real>>,
    col_fwd: Arc<dyn Fft<Real>>,
    col_inv: Arc<dyn Fft<Real>>,
}

/// Per-thread buffers for [`Fft2`].
pub(crate) struct Scratch {
    row: Vec<Real>,
    row_spec: Vec<Cpx>,
    r2c: Vec<Cpx>,
    c2r: Vec<Cpx>,
    col: Vec<Cpx>,
}

impl Fft2 {
    pub fn new(p: usize, q: usize) -> Self {
        let mut rp = RealFftPlanner::<Real>::new();
        let mut cp = FftPlanner::<Real>::new();
        Self {
            p,
            q,
            qh: q / 2 + 1,
            r2c: rp.plan_fft_forward(q),
            c2r: rp.plan_fft_inverse(q),
            col_fwd: cp.plan_fft_forward(p),
            col_inv: cp.plan_fft_inverse(p),
        }
    }

    /// Length of a half spectrum.
    pub fn spec_len(&self) -> usize {
        self.qh * self.p
    }

    pub fn scratch(&self) -> Scratch {
        Scratch {
            row: vec![0.0; self.q],
            row_spec: vec![Cpx::default(); self.qh],
            r2c: vec![Cpx::default(); self.r2c.get_scratch_len()],
            c2r: vec![Cpx::default(); self.c2r.get_scratch_len()],
            col: vec![Cpx::default(); self.col_fwd.get_inplace_scratch_len().max(self.col_inv.get_inplace_scratch_len())],
        }
    }

    /// Forward transform of `img`, whose rows `0..rows` and columns `0..cols` hold data (the rest
    /// of the `P x Q` image is zero): `img` is `rows x cols` row-major. `spec` gets the result.
    pub fn forward_padded(&self, img: &[Real], rows: usize, cols: usize, spec: &mut [Cpx], s: &mut Scratch) {
        debug_assert!(rows <= self.p && cols <= self.q && img.len() == rows * cols);
        spec.iter_mut().for_each(|v| *v = Cpx::default());
        for r in 0..rows {
            s.row[..cols].copy_from_slice(&img[r * cols..(r + 1) * cols]);
            s.row[cols..].iter_mut().for_each(|v| *v = 0.0);
            // Lengths are consistent by construction; the error case cannot occur.
            let _ = self.r2c.process_with_scratch(&mut s.row, &mut s.row_spec, &mut s.r2c);
            for (k, v) in s.row_spec.iter().enumerate() {
                spec[k * self.p + r] = *v;
            }
        }
        self.col_fwd.process_with_scratch(spec, &mut s.col);
    }

    /// Inverse transform of `spec` (destroyed) into `out`, `P x Q` row-major, scaled by `1/(PQ)`.
    /// Only rows `0..rows` are produced (the others are not needed by a valid-mode correlation).
    pub fn inverse_rows(&self, spec: &mut [Cpx], rows: usize, out: &mut [Real], s: &mut Scratch) {
        self.col_inv.process_with_scratch(spec, &mut s.col);
        let scale = 1.0 / (self.p * self.q) as Real;
        for r in 0..rows {
            for k in 0..self.qh {
                s.row_spec[k] = spec[k * self.p + r];
            }
            // A real signal's DC (and, for even Q, Nyquist) bins are real; drop rounding noise.
            s.row_spec[0].im = 0.0;
            if self.q.is_multiple_of(2) {
                s.row_spec[self.qh - 1].im = 0.0;
            }
            let _ = self.c2r.process_with_scratch(&mut s.row_spec, &mut s.row, &mut s.c2r);
            for (o, v) in out[r * self.q..(r + 1) * self.q].iter_mut().zip(&s.row) {
                *o = *v * scale;
            }
        }
    }
}

/// The smallest `n' >= n` whose prime factors are 2, 3, 5 and 7 (fast FFT lengths).
pub(crate) fn fast_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for f in [2, 3, 5, 7] {
            while r.is_multiple_of(f) {
                r /= f;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circular_correlation_matches_direct() {
        let (p, q) = (6usize, 10usize);
        let f = Fft2::new(p, q);
        let mut s = f.scratch();
        let a: Vec<Real> = (0..3 * 4).map(|i| ((i * 7 % 5) as Real) - 2.0).collect();
        let x: Vec<Real> = (0..p * q).map(|i| ((i * 13 % 11) as Real) * 0.1).collect();
        let (mut fa, mut fx) = (vec![Cpx::default(); f.spec_len()], vec![Cpx::default(); f.spec_len()]);
        f.forward_padded(&a, 3, 4, &mut fa, &mut s);
        f.forward_padded(&x, p, q, &mut fx, &mut s);
        let mut prod: Vec<Cpx> = fa.iter().zip(&fx).map(|(a, x)| a.conj() * x).collect();
        let mut out = vec![0.0; p * q];
        f.inverse_rows(&mut prod, p, &mut out, &mut s);
        for u in 0..=p - 3 {
            for v in 0..=q - 4 {
                let mut d = 0.0;
                for i in 0..3 {
                    for j in 0..4 {
                        d += a[i * 4 + j] * x[(u + i) * q + v + j];
                    }
                }
                assert!((out[u * q + v] - d).abs() < 1e-4, "{u} {v}: {} vs {d}", out[u * q + v]);
            }
        }
    }

    #[test]
    fn fast_lengths() {
        assert_eq!(fast_len(160), 160);
        assert_eq!(fast_len(107), 108);
        assert_eq!(fast_len(11), 12);
        assert_eq!(fast_len(1), 1);
    }
}
