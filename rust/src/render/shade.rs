//! Shading: surface colour × (ambient + Lambert direct light × sun visibility), procedural
//! texture detail keyed on world position, a sky gradient with sun glow and clouds, and haze.
//!
//! Colours are RGB in `[0, 1]` in the albedo's (sRGB-encoded) space; lighting multiplies them
//! directly, which is what the contract asks for and keeps aerial and ground views consistent.

use super::noise::{fbm2, fbm3};
use super::raycast::{any_object_hit, Hit, Part};
use super::scene::{Lighting, Scene};

pub type Rgb = [f32; 3];

/// Grey-brown bark; trunks are the object colour darkened ×0.45, mixed half-way to it.
const BARK: Rgb = [0.40, 0.33, 0.26];

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn scale(c: Rgb, s: f32) -> Rgb {
    [c[0] * s, c[1] * s, c[2] * s]
}

#[inline]
fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

#[inline]
fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Whether the segment from `p` towards the sun meets an object (any hit). Terrain self-shadow
/// is left to the Lambert term (the terrain is gentle) and ground cast shadows to the
/// precomputed `shadow` raster.
pub fn sun_blocked(scene: &Scene, p: [f64; 3], skip: u32) -> bool {
    let s = scene.light.sun;
    if s[2] <= 0.0 {
        return true;
    }
    let bins = &scene.bins;
    if bins.nx == 0 {
        return false;
    }
    // Nothing can block above the tallest object.
    let z_top = bins.top;
    if p[2] >= z_top {
        return false;
    }
    let t1 = ((z_top - p[2]) / s[2]).min(120.0);
    any_object_hit(scene, p, s, 0.05, t1, skip)
}

/// Colour of the sky seen along unit direction `d` from `o` (gradient, sun glow, clouds).
pub fn sky(light: &Lighting, o: [f64; 3], d: [f64; 3], pixel_angle: f64) -> Rgb {
    let h = light.sky;
    let e = d[2].clamp(-1.0, 1.0);
    let zenith = [h[0] * 0.52, h[1] * 0.66, h[2] * 0.93];
    let horizon = [(h[0] * 1.06).min(1.0), (h[1] * 1.05).min(1.0), (h[2] * 1.03).min(1.0)];
    let mut c = if e >= 0.0 { mix(horizon, zenith, e.sqrt() as f32) } else { scale(horizon, 1.0 - 0.12 * (-e * 4.0).min(1.0) as f32) };
    if e > 0.01 {
        // Clouds on a layer 1500 m up, faded towards the horizon.
        let s = 1500.0 / e;
        let (x, y) = (o[0] + d[0] * s, o[1] + d[1] * s);
        let foot = s * pixel_angle / e;
        let v = fbm2(x, y, 1200.0, 5, foot, 0xC10D) as f64;
        let density = smoothstep(0.02, 0.32, v) * smoothstep(0.02, 0.25, e);
        let shade = 0.86 + 0.14 * (0.5 + fbm2(x + 311.0, y - 97.0, 400.0, 3, foot, 0xC10E) as f64).clamp(0.0, 1.0);
        let cloud = [0.93 * shade as f32, 0.94 * shade as f32, 0.96 * shade as f32];
        c = mix(c, cloud, (0.9 * density) as f32);
    }
    let cs = dot(d, light.sun).max(0.0);
    let glow = (0.45 * cs.powi(256) + 0.12 * cs.powi(12)) as f32;
    [(c[0] + glow).min(1.0), (c[1] + 0.93 * glow).min(1.0), (c[2] + 0.78 * glow).min(1.0)]
}

/// Mix the horizon sky colour in over distance `dist` (metres), reaching the full sky colour at
/// `max_range` so that the edge of the rendered range is invisible.
pub fn haze(light: &Lighting, c: Rgb, dist: f64, max_range: f64) -> Rgb {
    let fog = 1.0 - (-(light.haze as f64) * dist).exp();
    let fade = smoothstep(0.7 * max_range, max_range, dist);
    let f = fog.max(fade) as f32;
    let h = light.sky;
    let horizon = [(h[0] * 1.06).min(1.0), (h[1] * 1.05).min(1.0), (h[2] * 1.03).min(1.0)];
    mix(c, horizon, f)
}

/// Lighting factor `ambient + lambert × visibility`.
#[inline]
fn light_factor(light: &Lighting, n: [f64; 3], vis: f32) -> f32 {
    light.ambient + (dot(n, light.sun).max(0.0) as f32) * vis
}

/// Colour of the surface at hit `hit` (world point `p`), seen with a pixel footprint of
/// `footprint` metres. `cast_shadows` traces sun rays for object surfaces.
pub fn surface(scene: &Scene, hit: &Hit, p: [f64; 3], footprint: f64, cast_shadows: bool) -> Rgb {
    let light = &scene.light;
    let n = hit.normal;
    let lit = |n: [f64; 3], skip: u32| -> f32 {
        if dot(n, light.sun) <= 0.0 {
            return 0.0;
        }
        if cast_shadows && sun_blocked(scene, p, skip) {
            0.0
        } else {
            1.0
        }
    };
    match hit.part {
        Part::Ground => {
            let a = scene.albedo.sample(p[0], p[1]);
            let base = [a[0] / 255.0, a[1] / 255.0, a[2] / 255.0];
            // Soft detail: a broad brightness variation, a fine grain (grass tufts, pebbles)
            // and a slight green/brown shift; all fade out where a pixel covers them.
            let broad = fbm2(p[0], p[1], 2.4, 3, footprint, 11);
            let grain = fbm2(p[0], p[1], 0.3, 3, footprint, 13);
            let k = light.ground_detail;
            let m = 1.0 + k * (0.28 * broad + 0.45 * grain);
            let g = k * 0.12 * fbm2(p[0], p[1], 0.8, 1, footprint, 12);
            let c = [base[0] * m * (1.0 - 0.5 * g), base[1] * m * (1.0 + g), base[2] * m * (1.0 - 0.3 * g)];
            scale(c, light_factor(light, n, scene.shadow_at(p[0], p[1])))
        }
        Part::Trunk => {
            let obj = &scene.objects[hit.object as usize];
            let ang = (p[1] - obj.y).atan2(p[0] - obj.x) * obj.p0;
            // Bark: vertical streaks (stretched along z) plus knots.
            let bark = fbm2(ang * 9.0, p[2] * 1.2, 1.0, 3, footprint * 9.0, obj.seed);
            let col = mix(scale(obj.color, 0.45), BARK, 0.5);
            let c = scale(col, 1.0 + 0.6 * bark);
            // Under the canopy only sky from the sides reaches the trunk.
            let ao = 0.7 + 0.3 * (((obj.z_base + obj.h - p[2]) / obj.h.max(0.1)).clamp(0.0, 1.0) as f32);
            // The trunk's own crown may shade it: no object is skipped.
            scale(c, light.ambient * ao + (dot(n, light.sun).max(0.0) as f32) * lit(n, u32::MAX))
        }
        Part::Canopy => {
            let obj = &scene.objects[hit.object as usize];
            // Position in the crown's normalised frame: radius 1 is the crown's outer hull.
            let q = [(p[0] - obj.x) / obj.a, (p[1] - obj.y) / obj.a, (p[2] - obj.cz) / obj.b];
            let r = dot(q, q).sqrt();
            let core = obj.clumps[0][3] as f64;
            let outer = if obj.p1 > 0.0 { smoothstep(core - 0.05, 1.0, r) as f32 } else { 1.0 };
            let rel = ((q[2] + 1.0) * 0.5).clamp(0.0, 1.0) as f32;
            // Leaves at two scales; the crevices between clumps and the underside see less sky.
            let leaf = fbm3(p[0], p[1], p[2], 0.9, 4, footprint, obj.seed ^ 0xA5A5);
            let amp = 0.35 + 0.5 * obj.p1 as f32;
            let m = (1.0 + amp * leaf).max(0.2);
            let hue = 0.10 * fbm3(p[0], p[1], p[2], 3.0, 1, footprint, obj.seed);
            let c = [obj.color[0] * m * (1.0 + hue), obj.color[1] * m, obj.color[2] * m * (1.0 - hue)];
            let ao = (0.4 + 0.6 * outer) * (0.55 + 0.45 * rel);
            let vis = lit(n, hit.object) * (0.55 + 0.45 * outer);
            scale(c, light.ambient * ao + (dot(n, light.sun).max(0.0) as f32) * vis)
        }
        Part::Blob => {
            let obj = &scene.objects[hit.object as usize];
            let rock = obj.p0 < 0.7;
            let m = if rock {
                1.0 + (0.25 + 0.5 * obj.p1 as f32) * fbm3(p[0], p[1], p[2], 0.8, 4, footprint, obj.seed)
            } else {
                (1.0 + (0.4 + 0.6 * obj.p1 as f32) * fbm3(p[0], p[1], p[2], 0.45, 3, footprint, obj.seed)).max(0.2)
            };
            let c = scale(obj.color, m);
            let rel = ((p[2] - obj.z_base) / (obj.cz + obj.b - obj.z_base).max(0.05)).clamp(0.0, 1.0) as f32;
            let ao = 0.5 + 0.5 * rel;
            let vis = lit(n, hit.object) * scene.shadow_at(p[0], p[1]).max(0.35 * rel);
            scale(c, light.ambient * ao + (dot(n, light.sun).max(0.0) as f32) * vis)
        }
        Part::Wall | Part::Roof => {
            let obj = &scene.objects[hit.object as usize];
            let roof = hit.part == Part::Roof;
            let base = if roof { obj.color } else { scale(obj.color, 0.7) };
            let m = if roof {
                // Shingle rows along the box's local y axis.
                let ly = -obj.sin_yaw * (p[0] - obj.x) + obj.cos_yaw * (p[1] - obj.y);
                let rows = if footprint < 0.15 { 0.05 * ((ly * std::f64::consts::TAU / 0.3).sin() as f32) } else { 0.0 };
                1.0 + rows + 0.12 * fbm2(p[0], p[1], 1.5, 3, footprint, obj.seed)
            } else {
                // Horizontal siding.
                let siding = if footprint < 0.1 { 0.06 * ((p[2] * std::f64::consts::TAU / 0.22).sin() as f32) } else { 0.0 };
                1.0 + siding + 0.1 * fbm3(p[0], p[1], p[2], 2.0, 3, footprint, obj.seed)
            };
            let c = scale(base, m);
            scale(c, light_factor(light, n, lit(n, hit.object)))
        }
    }
}

/// Highest surface straight below `(x, y)` (the orthographic view's ray), with the height of
/// the hit. Beyond the terrain raster the clamped edge height is used.
pub fn top_surface(scene: &Scene, x: f64, y: f64) -> (Hit, f64) {
    let z0 = scene.terrain.h_max.max(scene.bins.top) + 1.0;
    let t1 = z0 - scene.terrain.h_min + 1.0;
    match super::raycast::trace(scene, [x, y, z0], [0.0, 0.0, -1.0], 0.0, t1) {
        Some(hit) => (hit, z0 - hit.t),
        None => {
            let (h, g) = scene.terrain.height_grad(x, y);
            let normal = super::terrain::Terrain::normal_from_grad(g);
            (Hit { t: z0 - h, normal, part: Part::Ground, object: u32::MAX }, h)
        }
    }
}
