//! Ray casting: analytic ray/cylinder, ray/ellipsoid and ray/box tests, a 2-D DDA through the
//! object bins, and the closest hit of a ray against terrain and objects.
//!
//! Rays are `o + t·d` in world metres; `d` need not be unit length (the camera passes
//! `R·K⁻¹·(u, v, 1)` so that `t` is the optical-frame depth).

use super::scene::{Kind, Object, Scene, FOOTING};

/// Which surface a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Ground,
    Trunk,
    Canopy,
    /// A bush or rock.
    Blob,
    Wall,
    Roof,
}

/// The closest hit of a ray.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub t: f64,
    /// Unit surface normal (world), facing the ray.
    pub normal: [f64; 3],
    pub part: Part,
    /// Index into `Scene::objects` (unused for the ground).
    pub object: u32,
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = dot(v, v).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// Smallest root `t ∈ [t0, t1]` of `a·t² + 2·b·t + c = 0` (`a > 0`), or `None`.
#[inline]
fn first_root(a: f64, b: f64, c: f64, t0: f64, t1: f64) -> Option<f64> {
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let near = (-b - sq) / a;
    if near >= t0 && near <= t1 {
        return Some(near);
    }
    let far = (-b + sq) / a;
    // `near < t0 <= far`: the ray starts inside; report the start.
    if near < t0 && far >= t0 {
        return Some(t0).filter(|&t| t <= t1);
    }
    None
}

/// Ray vs. a vertical cylinder (axis through `(cx, cy)`, radius `r`, `z ∈ [z0, z1]`), with caps.
pub fn cylinder(o: [f64; 3], d: [f64; 3], cx: f64, cy: f64, r: f64, z0: f64, z1: f64, t0: f64, t1: f64) -> Option<(f64, [f64; 3])> {
    let (px, py) = (o[0] - cx, o[1] - cy);
    let a = d[0] * d[0] + d[1] * d[1];
    let mut best: Option<(f64, [f64; 3])> = None;
    if a > 1e-18 {
        let b = px * d[0] + py * d[1];
        let c = px * px + py * py - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            if t >= t0 && t <= t1 {
                let z = o[2] + t * d[2];
                if z >= z0 && z <= z1 {
                    let n = [(px + t * d[0]) / r, (py + t * d[1]) / r, 0.0];
                    best = Some((t, n));
                }
            }
        }
    }
    // Caps (the top one is visible from above when no canopy covers it).
    if d[2] != 0.0 {
        for (zc, nz) in [(z1, 1.0), (z0, -1.0)] {
            let t = (zc - o[2]) / d[2];
            if t >= t0 && t <= t1 && best.map_or(true, |(bt, _)| t < bt) && nz * d[2] < 0.0 {
                let (x, y) = (px + t * d[0], py + t * d[1]);
                if x * x + y * y <= r * r {
                    best = Some((t, [0.0, 0.0, nz]));
                }
            }
        }
    }
    best
}

/// Ray vs. the ellipsoid with semi-axes `(ra, ra, rb)` centred at `c`.
pub fn ellipsoid(o: [f64; 3], d: [f64; 3], c: [f64; 3], ra: f64, rb: f64, t0: f64, t1: f64) -> Option<(f64, [f64; 3])> {
    // Scale z so that the ellipsoid becomes a sphere of radius ra.
    let s = ra / rb;
    let p = [o[0] - c[0], o[1] - c[1], (o[2] - c[2]) * s];
    let q = [d[0], d[1], d[2] * s];
    let a = dot(q, q);
    let b = dot(p, q);
    let cc = dot(p, p) - ra * ra;
    let t = first_root(a, b, cc, t0, t1)?;
    let h = [o[0] + t * d[0] - c[0], o[1] + t * d[1] - c[1], o[2] + t * d[2] - c[2]];
    Some((t, normalize([h[0] / (ra * ra), h[1] / (ra * ra), h[2] / (rb * rb)])))
}

/// Ray vs. a box of half-extents `(hx, hy)` yawed by `(cos, sin)` about `(cx, cy)`, `z ∈ [z0, z1]`.
/// Returns `t`, the world normal and whether the roof (top face) was hit.
#[allow(clippy::too_many_arguments)]
pub fn yawed_box(o: [f64; 3], d: [f64; 3], cx: f64, cy: f64, cos: f64, sin: f64, hx: f64, hy: f64, z0: f64, z1: f64, t0: f64, t1: f64) -> Option<(f64, [f64; 3], bool)> {
    // Into the box frame: local = R(−yaw)·(p − c).
    let (px, py) = (o[0] - cx, o[1] - cy);
    let lo = [cos * px + sin * py, -sin * px + cos * py, o[2]];
    let ld = [cos * d[0] + sin * d[1], -sin * d[0] + cos * d[1], d[2]];
    let lo_b = [-hx, -hy, z0];
    let hi_b = [hx, hy, z1];
    let (mut tn, mut tf) = (t0, t1);
    let mut axis = usize::MAX;
    let mut sign = 0.0;
    for k in 0..3 {
        if ld[k] == 0.0 {
            if lo[k] < lo_b[k] || lo[k] > hi_b[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / ld[k];
        let (mut ta, mut tb) = ((lo_b[k] - lo[k]) * inv, (hi_b[k] - lo[k]) * inv);
        let mut s = -1.0;
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
            s = 1.0;
        }
        if ta > tn {
            tn = ta;
            axis = k;
            sign = s;
        }
        tf = tf.min(tb);
        if tn > tf {
            return None;
        }
    }
    if axis == usize::MAX {
        // Started inside the box.
        return Some((t0, [-d[0], -d[1], -d[2]], false)).map(|(t, n, r)| (t, normalize(n), r));
    }
    let ln = match axis {
        0 => [sign, 0.0, 0.0],
        1 => [0.0, sign, 0.0],
        _ => [0.0, 0.0, sign],
    };
    // Back to world: R(yaw)·n.
    let n = [cos * ln[0] - sin * ln[1], sin * ln[0] + cos * ln[1], ln[2]];
    Some((tn, n, axis == 2 && sign > 0.0))
}

/// Closest hit of the ray with one object in `[t0, t1]`.
pub fn object_hit(obj: &Object, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64) -> Option<(f64, [f64; 3], Part)> {
    match obj.kind {
        Kind::Tree => {
            let canopy = canopy_hit(obj, o, d, t0, t1);
            let t_lim = canopy.map_or(t1, |c| c.0);
            let trunk = if obj.p0 > 0.0 {
                cylinder(o, d, obj.x, obj.y, obj.p0, obj.z_base - FOOTING, obj.cz, t0, t_lim).map(|(t, n)| (t, n, Part::Trunk))
            } else {
                None
            };
            trunk.or(canopy)
        }
        Kind::Blob => ellipsoid(o, d, [obj.x, obj.y, obj.cz], obj.a, obj.b, t0, t1).map(|(t, n)| (t, n, Part::Blob)),
        Kind::Building => yawed_box(o, d, obj.x, obj.y, obj.cos_yaw, obj.sin_yaw, obj.a, obj.b, obj.z_base - FOOTING, obj.z_base + obj.h, t0, t1)
            .map(|(t, n, roof)| (t, n, if roof { Part::Roof } else { Part::Wall })),
    }
}

/// Canopy: a union of spheres in the crown's normalised frame (`(p − c) / (a, a, b)`, where the
/// crown's bounding ellipsoid is the unit sphere): a core and clumps around it (see
/// `scene::crown_clumps`), which gives lumpy silhouettes and clump-wise shading.
fn canopy_hit(obj: &Object, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64) -> Option<(f64, [f64; 3], Part)> {
    let inv = [1.0 / obj.a, 1.0 / obj.a, 1.0 / obj.b];
    let p = [(o[0] - obj.x) * inv[0], (o[1] - obj.y) * inv[1], (o[2] - obj.cz) * inv[2]];
    let q = [d[0] * inv[0], d[1] * inv[1], d[2] * inv[2]];
    let qq = dot(q, q);
    // Bounding sphere first.
    first_root(qq, dot(p, q), dot(p, p) - 1.0, t0, t1)?;
    let mut best: Option<(f64, usize)> = None;
    for (k, c) in obj.clumps.iter().enumerate() {
        let (cx, cy, cz, r) = (c[0] as f64, c[1] as f64, c[2] as f64, c[3] as f64);
        let pc = [p[0] - cx, p[1] - cy, p[2] - cz];
        let lim = best.map_or(t1, |b| b.0);
        if let Some(t) = first_root(qq, dot(pc, q), dot(pc, pc) - r * r, t0, lim) {
            if best.map_or(true, |b| t < b.0) {
                best = Some((t, k));
            }
        }
        if obj.p1 <= 0.0 {
            break;
        }
    }
    let (t, k) = best?;
    let c = obj.clumps[k];
    let h = [p[0] + t * q[0] - c[0] as f64, p[1] + t * q[1] - c[1] as f64, p[2] + t * q[2] - c[2] as f64];
    // Normal of the normalised sphere mapped back through the scaling (inverse transpose).
    Some((t, normalize([h[0] * inv[0], h[1] * inv[1], h[2] * inv[2]]), Part::Canopy))
}

/// Walk the bins crossed by the ray on `[t0, t1]` in order (2-D DDA), calling
/// `visit(objects, cull_records, t_enter, t_exit)` for each bin whose contents' vertical extent the ray
/// segment overlaps; stops when `visit` returns `true`.
pub fn walk_bins(scene: &Scene, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64, mut visit: impl FnMut(&[u32], &[[f32; 4]], f64, f64) -> bool) {
    let bins = &scene.bins;
    if bins.nx == 0 || !(t0 <= t1) {
        return;
    }
    let cell = bins.cell;
    let go = [(o[0] - bins.x0) / cell, (o[1] - bins.y0) / cell];
    let gd = [d[0] / cell, d[1] / cell];
    let ext = [bins.nx as f64, bins.ny as f64];
    let (mut ta, mut tb) = (t0, t1);
    for k in 0..2 {
        if gd[k] == 0.0 {
            if go[k] < 0.0 || go[k] >= ext[k] {
                return;
            }
        } else {
            let e0 = (0.0 - go[k]) / gd[k];
            let e1 = (ext[k] - go[k]) / gd[k];
            ta = ta.max(e0.min(e1));
            tb = tb.min(e0.max(e1));
        }
    }
    if !(ta <= tb) {
        return;
    }
    let px = go[0] + ta * gd[0];
    let py = go[1] + ta * gd[1];
    let mut i = (px.floor().max(0.0) as usize).min(bins.nx - 1) as isize;
    let mut j = (py.floor().max(0.0) as usize).min(bins.ny - 1) as isize;
    let step_i: isize = if gd[0] > 0.0 { 1 } else { -1 };
    let step_j: isize = if gd[1] > 0.0 { 1 } else { -1 };
    let dt_i = if gd[0] != 0.0 { (1.0 / gd[0]).abs() } else { f64::INFINITY };
    let dt_j = if gd[1] != 0.0 { (1.0 / gd[1]).abs() } else { f64::INFINITY };
    let next = |g: f64, gdk: f64, idx: isize| -> f64 {
        if gdk > 0.0 {
            ((idx + 1) as f64 - g) / gdk
        } else if gdk < 0.0 {
            (idx as f64 - g) / gdk
        } else {
            f64::INFINITY
        }
    };
    let mut t_i = next(go[0], gd[0], i);
    let mut t_j = next(go[1], gd[1], j);
    let mut t_enter = ta;
    loop {
        let t_exit = t_i.min(t_j).min(tb);
        let k = j as usize * bins.nx + i as usize;
        let z_a = o[2] + t_enter * d[2];
        let z_b = o[2] + t_exit * d[2];
        let (z_lo, z_hi) = if z_a < z_b { (z_a, z_b) } else { (z_b, z_a) };
        if z_lo <= bins.zmax[k] as f64 && z_hi >= bins.zmin[k] as f64 {
            let (items, cull) = bins.bin_cull(i as usize, j as usize);
            if visit(items, cull, t_enter, t_exit) {
                return;
            }
        }
        if t_exit >= tb {
            return;
        }
        t_enter = t_exit;
        if t_i < t_j {
            i += step_i;
            t_i += dt_i;
            if i < 0 || i >= bins.nx as isize {
                return;
            }
        } else {
            j += step_j;
            t_j += dt_j;
            if j < 0 || j >= bins.ny as isize {
                return;
            }
        }
    }
}

/// A cheap conservative test: can the ray's line pass within the record's radius of its centre?
#[inline(always)]
fn may_hit(c: &[f32; 4], o: [f64; 3], d: [f64; 3], dxy2: f64) -> bool {
    let ex = c[0] as f64 - o[0];
    let ey = c[1] as f64 - o[1];
    let r2 = c[2] as f64;
    if dxy2 > 1e-18 {
        let cross = ex * d[1] - ey * d[0];
        cross * cross <= r2 * dxy2
    } else {
        ex * ex + ey * ey <= r2
    }
}

/// Closest object hit along the ray for `t ∈ [t0, t1]`.
pub fn objects_hit(scene: &Scene, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let dxy2 = d[0] * d[0] + d[1] * d[1];
    walk_bins(scene, o, d, t0, t1, |items, cull, _, t_exit| {
        for (&idx, c) in items.iter().zip(cull) {
            if !may_hit(c, o, d, dxy2) {
                continue;
            }
            let limit = best.map_or(t1, |h| h.t);
            if let Some((t, n, part)) = object_hit(&scene.objects[idx as usize], o, d, t0, limit) {
                if t < limit {
                    best = Some(Hit { t, normal: n, part, object: idx });
                }
            }
        }
        // Objects span bins: a hit is final once it lies before the end of this bin.
        best.is_some_and(|h| h.t <= t_exit)
    });
    best
}

/// Whether any object other than `skip` meets the ray on `[t0, t1]`.
pub fn any_object_hit(scene: &Scene, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64, skip: u32) -> bool {
    let mut found = false;
    let dxy2 = d[0] * d[0] + d[1] * d[1];
    walk_bins(scene, o, d, t0, t1, |items, cull, _, _| {
        found = items
            .iter()
            .zip(cull)
            .any(|(&idx, c)| idx != skip && may_hit(c, o, d, dxy2) && object_hit(&scene.objects[idx as usize], o, d, t0, t1).is_some());
        found
    });
    found
}

/// Closest hit of the ray against terrain and objects within `t ∈ [t0, t1]`.
///
/// Objects first (their bins are culled by height, so a ray that has gone under the ground
/// skips them cheaply), then the terrain up to the object hit.
pub fn trace(scene: &Scene, o: [f64; 3], d: [f64; 3], t0: f64, t1: f64) -> Option<Hit> {
    let obj = objects_hit(scene, o, d, t0, t1);
    let t_lim = obj.map_or(t1, |h| h.t);
    match scene.terrain.intersect(o, d, t0, t_lim) {
        Some(g) => Some(Hit { t: g.t, normal: g.normal, part: Part::Ground, object: u32::MAX }),
        None => obj,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_primitives() {
        let o = [0.0, 0.0, 1.0];
        // Cylinder at x = 10, radius 0.5: the +x ray hits at 9.5 with normal −x.
        let (t, n) = cylinder(o, [1.0, 0.0, 0.0], 10.0, 0.0, 0.5, 0.0, 5.0, 0.0, 100.0).unwrap();
        assert!((t - 9.5).abs() < 1e-12 && (n[0] + 1.0).abs() < 1e-12);
        // Above its top: miss; from above onto the cap: hit.
        assert!(cylinder([0.0, 0.0, 6.0], [1.0, 0.0, 0.0], 10.0, 0.0, 0.5, 0.0, 5.0, 0.0, 100.0).is_none());
        let (t, n) = cylinder([10.0, 0.0, 9.0], [0.0, 0.0, -1.0], 10.0, 0.0, 0.5, 0.0, 5.0, 0.0, 100.0).unwrap();
        assert!((t - 4.0).abs() < 1e-12 && n[2] == 1.0);
        // Ellipsoid (2, 2, 1) at (10, 0, 1): entry at x = 8.
        let (t, n) = ellipsoid(o, [1.0, 0.0, 0.0], [10.0, 0.0, 1.0], 2.0, 1.0, 0.0, 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-12 && (n[0] + 1.0).abs() < 1e-12);
        // From above: top at z = 2.
        let (t, n) = ellipsoid([10.0, 0.0, 10.0], [0.0, 0.0, -1.0], [10.0, 0.0, 1.0], 2.0, 1.0, 0.0, 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-12 && (n[2] - 1.0).abs() < 1e-12);
        // Box yawed 90°: half-extents (4, 1) become (1, 4) in x/y.
        let (t, n, roof) = yawed_box(o, [1.0, 0.0, 0.0], 10.0, 0.0, 0.0, 1.0, 4.0, 1.0, 0.0, 3.0, 0.0, 100.0).unwrap();
        assert!((t - 9.0).abs() < 1e-12 && (n[0] + 1.0).abs() < 1e-12 && !roof);
        let (t, _, roof) = yawed_box([10.0, 3.5, 10.0], [0.0, 0.0, -1.0], 10.0, 0.0, 0.0, 1.0, 4.0, 1.0, 0.0, 3.0, 0.0, 100.0).unwrap();
        assert!((t - 7.0).abs() < 1e-12 && roof);
        assert!(yawed_box([10.0, 4.5, 10.0], [0.0, 0.0, -1.0], 10.0, 0.0, 0.0, 1.0, 4.0, 1.0, 0.0, 3.0, 0.0, 100.0).is_none());
    }
}
