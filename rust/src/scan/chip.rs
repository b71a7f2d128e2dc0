//! Chip mode: one ground embedding `E_G (D,)` dotted with the embeddings of aerial chips cut at a
//! grid of yaws and offsets, `(R, X, Y, D) -> (R, X, Y)`.

use rayon::prelude::*;

use crate::error::{fmt_shape, BevlocError, Result};

/// `out[r, i, j] = sum_d ground[d] * chips[r, i, j, d]` (f64 sums), `shape = [R, X, Y, D]`.
pub fn chip_scores(ground: &[f32], chips: &[f32], shape: [usize; 4]) -> Result<Vec<f32>> {
    let d = shape[3];
    if ground.is_empty() {
        return Err(BevlocError::empty("ground"));
    }
    if d != ground.len() {
        return Err(BevlocError::shape("chips", format!("(R, X, Y, {}) (D of ground)", ground.len()), fmt_shape(&shape)));
    }
    if shape[..3].contains(&0) {
        return Err(BevlocError::empty("chips"));
    }
    if chips.len() != shape.iter().product::<usize>() {
        return Err(BevlocError::shape("chips", fmt_shape(&shape), format!("{} elements", chips.len())));
    }
    if let Some(k) = ground.iter().position(|v| !v.is_finite()) {
        return Err(BevlocError::value("ground", format!("non-finite value {} at index {k}", ground[k])));
    }
    crate::parallel::install("chip_scores", || {
        chips
            .par_chunks(d)
            .enumerate()
            .map(|(k, e)| {
                let s: f64 = e.iter().zip(ground).map(|(&a, &b)| a as f64 * b as f64).sum();
                if s.is_finite() {
                    Ok(s as f32)
                } else {
                    let (r, i, j) = (k / (shape[1] * shape[2]), (k / shape[2]) % shape[1], k % shape[2]);
                    Err(BevlocError::value("chips", format!("non-finite embedding at ({r}, {i}, {j})")))
                }
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dots_and_errors() {
        let g = [1.0f32, 2.0];
        let chips = [1.0f32, 1.0, 0.0, 1.0, -1.0, 0.5];
        let s = chip_scores(&g, &chips, [1, 3, 1, 2]).unwrap();
        assert_eq!(s, vec![3.0, 2.0, 0.0]);
        assert!(matches!(chip_scores(&g, &chips, [1, 2, 1, 3]), Err(BevlocError::Shape { .. })));
        assert!(matches!(chip_scores(&[], &[], [1, 1, 1, 0]), Err(BevlocError::Empty { .. })));
        let bad = [1.0f32, f32::NAN, 0.0, 1.0, 0.0, 0.0];
        let e = chip_scores(&g, &bad, [1, 3, 1, 2]).unwrap_err();
        assert!(e.to_string().contains("(0, 0, 0)"), "{e}");
    }
}
