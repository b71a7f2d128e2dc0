//! Four-lane bilinear interpolation of one 3- or 4-channel sample: the channels of a pixel sit
//! in the lanes of one SSE2 vector on x86_64 (SSE2 is part of the x86_64 baseline, so no runtime
//! detection is needed) and in a plain `[f32; 4]` elsewhere.
//!
//! Every read goes through a bounds-checked slice of at least 4 elements. The intrinsics are
//! `unsafe` only because they require SSE2, which this module is compiled for only when the
//! target has it (`cfg(target_feature = "sse2")`, always true on x86_64); the vector load/store
//! reads/writes exactly the 4 elements of a slice checked just before.

use super::image::Sample;

/// A pixel component that can be loaded four at a time.
pub trait Lanes: Sample {
    /// `s[0..4]` as four f32 lanes (panics, like any slice index, if `s.len() < 4`).
    fn load4(s: &[Self]) -> Vec4;
}

#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod imp {
    use std::arch::x86_64::*;

    use super::Lanes;

    #[derive(Clone, Copy)]
    pub struct Vec4(__m128);

    impl Lanes for u8 {
        #[inline(always)]
        fn load4(s: &[u8]) -> Vec4 {
            let w = u32::from_le_bytes(s[..4].try_into().unwrap_or_else(|_| unreachable!()));
            // SAFETY: SSE2 is enabled for this build (module cfg); register-only operations.
            unsafe {
                let z = _mm_setzero_si128();
                let bytes = _mm_cvtsi32_si128(w as i32);
                Vec4(_mm_cvtepi32_ps(_mm_unpacklo_epi16(_mm_unpacklo_epi8(bytes, z), z)))
            }
        }
    }

    impl Lanes for f32 {
        #[inline(always)]
        fn load4(s: &[f32]) -> Vec4 {
            let s = &s[..4];
            // SAFETY: `s` holds 4 f32 (checked by the slice above); the load is unaligned; SSE2 is
            // enabled for this build (module cfg).
            Vec4(unsafe { _mm_loadu_ps(s.as_ptr()) })
        }
    }

    /// Bilinear interpolation between `a` (top-left), `b` (top-right), `d` (bottom-left) and
    /// `e` (bottom-right) at fractions `(fu, fv)`.
    #[inline(always)]
    pub fn bilinear(a: Vec4, b: Vec4, d: Vec4, e: Vec4, fu: f32, fv: f32) -> Vec4 {
        // SAFETY: SSE2 is enabled for this build (module cfg); register-only operations.
        unsafe {
            let (fu, fv) = (_mm_set1_ps(fu), _mm_set1_ps(fv));
            let t = _mm_add_ps(a.0, _mm_mul_ps(fu, _mm_sub_ps(b.0, a.0)));
            let s = _mm_add_ps(d.0, _mm_mul_ps(fu, _mm_sub_ps(e.0, d.0)));
            Vec4(_mm_add_ps(t, _mm_mul_ps(fv, _mm_sub_ps(s, t))))
        }
    }

    /// Write the 4 lanes to `out[0..4]`.
    #[inline(always)]
    pub fn store4(v: Vec4, out: &mut [f32]) {
        let out = &mut out[..4];
        // SAFETY: `out` holds 4 f32 (checked by the slice above); the store is unaligned; SSE2
        // is enabled for this build (module cfg).
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), v.0) }
    }

    /// Write the first `n <= 4` lanes to `out[0..n]`.
    #[inline(always)]
    pub fn store_n(v: Vec4, out: &mut [f32], n: usize) {
        let mut tmp = [0f32; 4];
        store4(v, &mut tmp);
        out[..n].copy_from_slice(&tmp[..n]);
    }
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
mod imp {
    use super::Lanes;
    use crate::tiling::image::Sample;

    #[derive(Clone, Copy)]
    pub struct Vec4([f32; 4]);

    impl Lanes for u8 {
        #[inline(always)]
        fn load4(s: &[u8]) -> Vec4 {
            Vec4([s[0].to_f32(), s[1].to_f32(), s[2].to_f32(), s[3].to_f32()])
        }
    }

    impl Lanes for f32 {
        #[inline(always)]
        fn load4(s: &[f32]) -> Vec4 {
            Vec4([s[0], s[1], s[2], s[3]])
        }
    }

    #[inline(always)]
    pub fn bilinear(a: Vec4, b: Vec4, d: Vec4, e: Vec4, fu: f32, fv: f32) -> Vec4 {
        let mut r = [0f32; 4];
        for c in 0..4 {
            let t = a.0[c] + fu * (b.0[c] - a.0[c]);
            let s = d.0[c] + fu * (e.0[c] - d.0[c]);
            r[c] = t + fv * (s - t);
        }
        Vec4(r)
    }

    #[inline(always)]
    pub fn store4(v: Vec4, out: &mut [f32]) {
        out[..4].copy_from_slice(&v.0);
    }

    #[inline(always)]
    pub fn store_n(v: Vec4, out: &mut [f32], n: usize) {
        out[..n].copy_from_slice(&v.0[..n]);
    }
}

pub use imp::{bilinear, store4, store_n, Vec4};
