//! Statistics of a score volume over (yaw, x, y): a softmax with a temperature, the top-k peaks
//! after non-maximum suppression, the probability-weighted mean and covariance of the position,
//! the circular mean and variance of the yaw and the marginals.
//!
//! `p_i = exp(s_i / T) / sum_j exp(s_j / T)` computed with the maximum subtracted; `-inf` scores
//! get probability 0. With `(x_i, y_i, yaw_i)` the coordinates of cell `i` (from `xs`, `ys`,
//! `yaws`): `mu = sum_i p_i (x_i, y_i)`, `Sigma = sum_i p_i (x_i - mu)(x_i - mu)^T` (the units and
//! frame of `xs`, `ys`: metres in the world frame when those are world coordinates), the yaw mean
//! `atan2(sum p sin, sum p cos)` and variance `sum p wrap(yaw - mean)^2`.

use rayon::prelude::*;

use crate::error::{BevlocError, Result};
// the crate's one angle wrap, into (−π, π] (the conventions in `lib.rs`)
use crate::geometry::wrap_angle as wrap;

/// One local maximum of the volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Indices into the volume `(r, i, j)`.
    pub index: [usize; 3],
    /// `(xs[i], ys[j], yaws[r])`.
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// The raw score and the probability of that cell.
    pub score: f32,
    pub prob: f64,
}

/// Everything [`volume_stats`] computes.
#[derive(Debug, Clone)]
pub struct VolumeStats {
    /// `(R, X, Y)` probabilities summing to 1.
    pub prob: Vec<f64>,
    /// `(x, y)` mean.
    pub mean: [f64; 2],
    /// Row-major 2x2 covariance of the position.
    pub cov: [f64; 4],
    /// Circular mean (rad, in (-pi, pi]) and variance (rad^2) of the yaw.
    pub yaw_mean: f64,
    pub yaw_var: f64,
    /// `p(yaw)`, `(R,)`, and `p(x, y)`, `(X, Y)`.
    pub yaw_marginal: Vec<f64>,
    pub xy_marginal: Vec<f64>,
    /// Best first; at most `top_k`.
    pub peaks: Vec<Peak>,
}

/// Statistics of `scores (R, X, Y)`. Peaks: the per-position maximum over yaw, then greedy
/// suppression of every position within `nms_radius` cells (Chebyshev) of a kept one.
#[allow(clippy::too_many_arguments)]
pub fn volume_stats(
    scores: &[f32],
    shape: [usize; 3],
    xs: &[f64],
    ys: &[f64],
    yaws: &[f64],
    temperature: f64,
    top_k: usize,
    nms_radius: usize,
) -> Result<VolumeStats> {
    let [r, nx, ny] = shape;
    if scores.is_empty() || r * nx * ny == 0 {
        return Err(BevlocError::empty("scores"));
    }
    for (name, arr, n) in [("xs", xs, nx), ("ys", ys, ny), ("yaws", yaws, r)] {
        if arr.len() != n {
            return Err(BevlocError::shape(name, format!("({n},) (from scores (R, X, Y) = {shape:?})"), format!("({},)", arr.len())));
        }
        if let Some(k) = arr.iter().position(|v| !v.is_finite()) {
            return Err(BevlocError::value(name, format!("non-finite value {} at index {k}", arr[k])));
        }
    }
    if !(temperature > 0.0 && temperature.is_finite()) {
        return Err(BevlocError::value("temperature", format!("must be finite and > 0, got {temperature}")));
    }
    if let Some(k) = scores.iter().position(|v| v.is_nan() || *v == f32::INFINITY) {
        let (a, i, j) = (k / (nx * ny), (k / ny) % nx, k % ny);
        return Err(BevlocError::value("scores", format!("{} at ({a}, {i}, {j}); only -inf may mark invalid cells", scores[k])));
    }
    let smax = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if smax == f32::NEG_INFINITY {
        return Err(BevlocError::value("scores", "every entry is -inf (no valid offset)"));
    }
    let prob = crate::parallel::install("volume_stats", || {
        let mut p: Vec<f64> =
            scores.par_iter().map(|&s| if s == f32::NEG_INFINITY { 0.0 } else { ((s as f64 - smax as f64) / temperature).exp() }).collect();
        // A sequential sum: rayon's parallel sum groups the terms by work stealing, so its float
        // result (and every registration after it) changed from run to run with the machine's load.
        let z: f64 = p.iter().sum();
        p.par_iter_mut().for_each(|v| *v /= z);
        Ok(p)
    })?;
    let plane = nx * ny;
    let mut yaw_marginal = vec![0.0; r];
    let mut xy_marginal = vec![0.0; plane];
    for a in 0..r {
        for k in 0..plane {
            let v = prob[a * plane + k];
            yaw_marginal[a] += v;
            xy_marginal[k] += v;
        }
    }
    let (mut mx, mut my) = (0.0, 0.0);
    for k in 0..plane {
        mx += xy_marginal[k] * xs[k / ny];
        my += xy_marginal[k] * ys[k % ny];
    }
    let mut cov = [0.0; 4];
    for k in 0..plane {
        let (dx, dy) = (xs[k / ny] - mx, ys[k % ny] - my);
        let p = xy_marginal[k];
        cov[0] += p * dx * dx;
        cov[1] += p * dx * dy;
        cov[3] += p * dy * dy;
    }
    cov[2] = cov[1];
    let (s, c) = yaw_marginal.iter().zip(yaws).fold((0.0, 0.0), |(s, c), (&p, &y)| (s + p * y.sin(), c + p * y.cos()));
    let yaw_mean = wrap(s.atan2(c));
    let yaw_var = yaw_marginal.iter().zip(yaws).map(|(&p, &y)| p * wrap(y - yaw_mean).powi(2)).sum();
    let peaks = find_peaks(scores, &prob, shape, xs, ys, yaws, top_k, nms_radius);
    Ok(VolumeStats { prob, mean: [mx, my], cov, yaw_mean, yaw_var, yaw_marginal, xy_marginal, peaks })
}

#[allow(clippy::too_many_arguments)]
fn find_peaks(scores: &[f32], prob: &[f64], shape: [usize; 3], xs: &[f64], ys: &[f64], yaws: &[f64], top_k: usize, rad: usize) -> Vec<Peak> {
    let [r, nx, ny] = shape;
    let plane = nx * ny;
    // Best yaw per position.
    let mut best: Vec<(f32, usize)> = vec![(f32::NEG_INFINITY, 0); plane];
    for a in 0..r {
        for k in 0..plane {
            let s = scores[a * plane + k];
            if s > best[k].0 {
                best[k] = (s, a);
            }
        }
    }
    let mut order: Vec<usize> = (0..plane).filter(|&k| best[k].0 > f32::NEG_INFINITY).collect();
    // Highest score first; ties broken by the lower flat index (deterministic).
    order.sort_by(|&a, &b| best[b].0.total_cmp(&best[a].0).then(a.cmp(&b)));
    let mut suppressed = vec![false; plane];
    let mut peaks = Vec::new();
    for k in order {
        if peaks.len() >= top_k {
            break;
        }
        if suppressed[k] {
            continue;
        }
        let (i, j, a) = (k / ny, k % ny, best[k].1);
        peaks.push(Peak { index: [a, i, j], x: xs[i], y: ys[j], yaw: yaws[a], score: best[k].0, prob: prob[a * plane + k] });
        for si in i.saturating_sub(rad)..(i + rad + 1).min(nx) {
            for sj in j.saturating_sub(rad)..(j + rad + 1).min(ny) {
                suppressed[si * ny + sj] = true;
            }
        }
    }
    peaks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_volume_recovers_mean_and_covariance() {
        let (nx, ny) = (61usize, 71usize);
        let xs: Vec<f64> = (0..nx).map(|i| 100.0 + i as f64 * 0.5).collect();
        let ys: Vec<f64> = (0..ny).map(|j| -20.0 + j as f64 * 0.5).collect();
        let (mx, my, sxx, sxy, syy) = (115.0, -3.0, 4.0, 1.5, 2.5);
        let det = sxx * syy - sxy * sxy;
        let mut scores = vec![0.0f32; nx * ny];
        for i in 0..nx {
            for j in 0..ny {
                let (dx, dy) = (xs[i] - mx, ys[j] - my);
                let q = (syy * dx * dx - 2.0 * sxy * dx * dy + sxx * dy * dy) / det;
                scores[i * ny + j] = (-0.5 * q) as f32;
            }
        }
        let st = volume_stats(&scores, [1, nx, ny], &xs, &ys, &[0.3], 1.0, 3, 2).unwrap();
        assert!((st.mean[0] - mx).abs() < 1e-3 && (st.mean[1] - my).abs() < 1e-3, "{:?}", st.mean);
        assert!((st.cov[0] - sxx).abs() < 1e-2 && (st.cov[1] - sxy).abs() < 1e-2 && (st.cov[3] - syy).abs() < 1e-2, "{:?}", st.cov);
        assert!((st.yaw_mean - 0.3).abs() < 1e-12 && st.yaw_var < 1e-20);
        assert_eq!(st.peaks[0].index, [0, 30, 34]);
        let sum: f64 = st.prob.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
    }

    #[test]
    fn neg_inf_gets_zero_probability_and_bad_input_is_refused() {
        let s = [0.0f32, f32::NEG_INFINITY, 1.0, 0.5];
        let st = volume_stats(&s, [2, 2, 1], &[0.0, 1.0], &[0.0], &[0.0, 3.0], 0.5, 10, 0).unwrap();
        assert_eq!(st.prob[1], 0.0);
        assert_eq!(st.peaks.len(), 2);
        assert_eq!(st.peaks[0].index, [1, 0, 0]);
        let e = volume_stats(&[f32::NEG_INFINITY; 2], [1, 2, 1], &[0.0, 1.0], &[0.0], &[0.0], 1.0, 1, 0).unwrap_err();
        assert!(e.to_string().contains("-inf"), "{e}");
        assert!(volume_stats(&s, [2, 2, 1], &[0.0], &[0.0], &[0.0, 3.0], 1.0, 1, 0).is_err());
        assert!(volume_stats(&s, [2, 2, 1], &[0.0, 1.0], &[0.0], &[0.0, 3.0], 0.0, 1, 0).is_err());
        let nan = [f32::NAN, 0.0, 0.0, 0.0];
        assert!(volume_stats(&nan, [2, 2, 1], &[0.0, 1.0], &[0.0], &[0.0, 3.0], 1.0, 1, 0).is_err());
    }

    #[test]
    fn normalisation_is_the_sequential_sum_bit_for_bit() {
        // Many threads and a volume large enough to be split: the result must not depend on how
        // the work was scheduled (it did with a parallel reduction).
        let (r, nx, ny) = (7, 61, 61);
        let scores: Vec<f32> = (0..r * nx * ny).map(|k| ((k as f32) * 0.37).sin()).collect();
        let xs: Vec<f64> = (0..nx).map(|i| i as f64 * 0.3).collect();
        let ys: Vec<f64> = (0..ny).map(|j| j as f64 * 0.3).collect();
        let yaws: Vec<f64> = (0..r).map(|a| a as f64 * 0.05).collect();
        let smax = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let e: Vec<f64> = scores.iter().map(|&s| ((s as f64 - smax) / 0.1).exp()).collect();
        let z: f64 = e.iter().sum();
        for _ in 0..5 {
            let st = volume_stats(&scores, [r, nx, ny], &xs, &ys, &yaws, 0.1, 4, 2).unwrap();
            assert!(st.prob.iter().zip(&e).all(|(&p, &v)| p.to_bits() == (v / z).to_bits()));
        }
    }

    #[test]
    fn yaw_mean_is_circular() {
        let deg = |d: f64| d.to_radians();
        let s = [0.0f32, 0.0];
        let st = volume_stats(&s, [2, 1, 1], &[0.0], &[0.0], &[deg(170.0), deg(-170.0)], 1.0, 1, 0).unwrap();
        assert!((st.yaw_mean.abs() - std::f64::consts::PI).abs() < 1e-9, "{}", st.yaw_mean);
        assert!((st.yaw_var - deg(10.0).powi(2)).abs() < 1e-9);
    }
}
