//! Deterministic procedural noise keyed on world position (stable across frames and runs).
//!
//! Value noise on an integer lattice: a hash of the lattice corner gives a value in `[0, 1)`,
//! interpolated with a quintic fade. `fbm2`/`fbm3` sum octaves and take a pixel *footprint*
//! (metres covered by one pixel at the hit point): octaves whose wavelength is shorter than about
//! two footprints are faded out, so distant surfaces turn smooth instead of sparkling.

/// A 32-bit integer hash with good avalanche (the "lowbias32" finaliser).
#[inline]
fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// `x.floor()` without a libm call (exact for |x| < 2^62; NaN maps to 0).
#[inline(always)]
pub fn ffloor(x: f64) -> f64 {
    let i = x as i64 as f64;
    if i > x {
        i - 1.0
    } else {
        i
    }
}

/// A well-mixed 32-bit hash of `x`.
#[inline]
pub fn hash_unit_u32(x: u32) -> u32 {
    hash32(x)
}

/// A hash of `x` mapped to `[0, 1)`.
#[inline]
pub fn hash_unit(x: u32) -> f32 {
    (hash32(x) >> 8) as f32 * (1.0 / 16_777_216.0)
}

#[inline]
fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Lattice value from a partial hash of the other coordinates and this axis' coordinate.
#[inline]
fn corner(partial: u32, i: i32) -> u32 {
    hash32((i as u32).wrapping_mul(0x9e37_79b1) ^ partial)
}

#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// 2-D value noise in `[0, 1)`, one lattice cell per unit.
pub fn value2(x: f64, y: f64, seed: u32) -> f32 {
    let fx = ffloor(x);
    let fy = ffloor(y);
    let (ix, iy) = (fx as i64 as i32, fy as i64 as i32);
    let tx = fade((x - fx) as f32);
    let ty = fade((y - fy) as f32);
    let s = seed.wrapping_mul(0x85eb_ca77);
    let h0 = hash32((iy as u32) ^ s);
    let h1 = hash32((iy.wrapping_add(1) as u32) ^ s);
    let jx = ix.wrapping_add(1);
    let a = lerp(unit(corner(h0, ix)), unit(corner(h0, jx)), tx);
    let b = lerp(unit(corner(h1, ix)), unit(corner(h1, jx)), tx);
    lerp(a, b, ty)
}

/// 3-D value noise in `[0, 1)`, one lattice cell per unit.
pub fn value3(x: f64, y: f64, z: f64, seed: u32) -> f32 {
    let (fx, fy, fz) = (ffloor(x), ffloor(y), ffloor(z));
    let (ix, iy, iz) = (fx as i64 as i32, fy as i64 as i32, fz as i64 as i32);
    let tx = fade((x - fx) as f32);
    let ty = fade((y - fy) as f32);
    let tz = fade((z - fz) as f32);
    let s = seed.wrapping_mul(0xc2b2_ae3d);
    let (jx, jy) = (ix.wrapping_add(1), iy.wrapping_add(1));
    let mut planes = [0.0f32; 2];
    for (k, plane) in planes.iter_mut().enumerate() {
        let hz = hash32((iz.wrapping_add(k as i32) as u32) ^ s);
        let hy0 = hash32((iy as u32).wrapping_mul(0x85eb_ca77) ^ hz);
        let hy1 = hash32((jy as u32).wrapping_mul(0x85eb_ca77) ^ hz);
        let a = lerp(unit(corner(hy0, ix)), unit(corner(hy0, jx)), tx);
        let b = lerp(unit(corner(hy1, ix)), unit(corner(hy1, jx)), tx);
        *plane = lerp(a, b, ty);
    }
    lerp(planes[0], planes[1], tz)
}

/// Weight of an octave of wavelength `wavelength` seen with pixel footprint `footprint` (both in
/// metres): 1 while the octave is well resolved, fading to 0 below two pixels per wavelength.
#[inline]
pub fn octave_weight(wavelength: f64, footprint: f64) -> f32 {
    let pixels_per_wave = wavelength / footprint.max(1e-9);
    ((pixels_per_wave - 2.0) / 2.0).clamp(0.0, 1.0) as f32
}

/// Sum of `octaves` octaves of `value(wavelength_o, seed_o) - 0.5`, each half the previous
/// wavelength and amplitude, faded by `footprint`, normalised to roughly `[-0.5, 0.5]`.
fn fractal(wavelength: f64, octaves: u32, footprint: f64, seed: u32, value: impl Fn(f64, u32) -> f32) -> f32 {
    let mut sum = 0.0f32;
    let mut norm = 0.0f32;
    let mut amp = 1.0f32;
    let mut wl = wavelength;
    for o in 0..octaves {
        let w = octave_weight(wl, footprint);
        if w > 0.0 {
            sum += amp * w * (value(wl, seed.wrapping_add(o * 1013)) - 0.5);
        }
        norm += amp;
        amp *= 0.5;
        wl *= 0.5;
    }
    if norm > 0.0 {
        sum / norm * 2.0
    } else {
        0.0
    }
}

/// Zero-mean 2-D fractal noise (roughly in `[-0.5, 0.5]`), base wavelength `wavelength` metres,
/// `octaves` octaves each half the previous wavelength and amplitude, faded by `footprint`.
pub fn fbm2(x: f64, y: f64, wavelength: f64, octaves: u32, footprint: f64, seed: u32) -> f32 {
    fractal(wavelength, octaves, footprint, seed, |wl, s| value2(x / wl, y / wl, s))
}

/// Zero-mean 3-D fractal noise, like [`fbm2`].
pub fn fbm3(x: f64, y: f64, z: f64, wavelength: f64, octaves: u32, footprint: f64, seed: u32) -> f32 {
    fractal(wavelength, octaves, footprint, seed, |wl, s| value3(x / wl, y / wl, z / wl, s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_deterministic_bounded_and_continuous() {
        for i in 0..2000 {
            let x = i as f64 * 0.37 - 300.0;
            let y = i as f64 * -0.91 + 17.0;
            let v = value2(x, y, 7);
            assert!((0.0..1.0).contains(&v));
            assert_eq!(v, value2(x, y, 7));
            let w = value3(x, y, 0.5 * x, 3);
            assert!((0.0..1.0).contains(&w));
            // Continuity: a tiny step changes the value a little.
            assert!((value2(x + 1e-6, y, 7) - v).abs() < 1e-3);
        }
        // Lattice points take the hashed value; different seeds decorrelate.
        assert_ne!(value2(3.0, 4.0, 1), value2(3.0, 4.0, 2));
    }

    #[test]
    fn fbm_fades_with_footprint() {
        let mut var_near = 0.0f32;
        for i in 0..500 {
            let x = i as f64 * 0.173;
            let near = fbm2(x, 2.0 * x, 1.0, 4, 0.01, 5);
            assert!(near.abs() <= 1.0);
            var_near += near * near;
            // A footprint far larger than the base wavelength removes all detail.
            assert_eq!(fbm2(x, 2.0 * x, 1.0, 4, 10.0, 5), 0.0);
        }
        assert!(var_near > 1.0, "fbm should vary, var sum {var_near}");
        assert_eq!(octave_weight(1.0, 0.1), 1.0);
        assert_eq!(octave_weight(1.0, 1.0), 0.0);
    }
}
