//! The scene: terrain rasters, the object list and the 2-D binning grid that accelerates rays.
//!
//! Rasters arrive north-up (row 0 = north edge, image-like): sample `[r, c]` sits at world
//! `x = (c + 0.5)·res`, `y = (rows − r − 0.5)·res` (world frame: local ENU metres, origin at the
//! world's south-west corner). Internally they are stored south-up (`row j` = `rows − 1 − r`) so
//! that grid coordinates grow with x and y; sampling is bilinear between sample centres and
//! clamps to the edge sample outside them.

use crate::error::{BevlocError, Result};

use super::noise;
use super::terrain::Terrain;

/// Columns of one object row: `[kind, x, y, z_base, a, b, h, r, g, b_col, p0, p1]`.
pub const OBJECT_COLS: usize = 12;

/// A bilinearly sampled raster with `C` channels, stored south-up.
#[derive(Debug, Clone)]
pub struct Raster<T, const C: usize> {
    /// Samples along x (columns).
    pub cols: usize,
    /// Samples along y (rows).
    pub rows: usize,
    /// Metres per sample.
    pub res: f64,
    /// `rows · cols · C` values, row `j` (from the south) major.
    pub data: Vec<T>,
}

impl<T: Copy + Into<f32>, const C: usize> Raster<T, C> {
    /// Build from north-up row-major `data` of shape `(rows, cols, C)`.
    pub fn from_north_up(data: &[T], rows: usize, cols: usize, res: f64) -> Self {
        debug_assert_eq!(data.len(), rows * cols * C);
        let mut out = Vec::with_capacity(data.len());
        for r in (0..rows).rev() {
            out.extend_from_slice(&data[r * cols * C..(r + 1) * cols * C]);
        }
        Self { cols, rows, res, data: out }
    }

    /// Value of channel `ch` at internal sample `(i, j)` (x index, y index), clamped to the edge.
    #[inline]
    pub fn at(&self, i: isize, j: isize, ch: usize) -> f32 {
        let i = i.clamp(0, self.cols as isize - 1) as usize;
        let j = j.clamp(0, self.rows as isize - 1) as usize;
        self.data[(j * self.cols + i) * C + ch].into()
    }

    /// Bilinear sample of every channel at world `(x, y)` (metres).
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> [f32; C] {
        let gx = x / self.res - 0.5;
        let gy = y / self.res - 0.5;
        let fx = noise::ffloor(gx);
        let fy = noise::ffloor(gy);
        let tx = (gx - fx) as f32;
        let ty = (gy - fy) as f32;
        let (i, j) = (fx.clamp(-2.0, 1e9) as isize, fy.clamp(-2.0, 1e9) as isize);
        let mut out = [0.0f32; C];
        for (ch, o) in out.iter_mut().enumerate() {
            let v00 = self.at(i, j, ch);
            let v10 = self.at(i + 1, j, ch);
            let v01 = self.at(i, j + 1, ch);
            let v11 = self.at(i + 1, j + 1, ch);
            let a = v00 + (v10 - v00) * tx;
            let b = v01 + (v11 - v01) * tx;
            *o = a + (b - a) * ty;
        }
        out
    }
}

/// What an object is; see the module docs of `crate::render` for the parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A trunk cylinder under an ellipsoidal canopy.
    Tree,
    /// An ellipsoid partly sunk into the ground (bush or rock).
    Blob,
    /// A yawed box (building).
    Building,
}

/// One object, with the derived quantities the ray tests need (metres, world frame).
#[derive(Debug, Clone)]
pub struct Object {
    pub kind: Kind,
    /// Centre on the ground, m.
    pub x: f64,
    pub y: f64,
    /// Base height (terrain height at the object), m.
    pub z_base: f64,
    /// Horizontal semi-axis (tree canopy, blob) or x half-extent (building), m.
    pub a: f64,
    /// Vertical semi-axis (tree canopy, blob) or y half-extent (building), m.
    pub b: f64,
    /// Trunk height to the canopy base (tree) or wall height (building), m.
    pub h: f64,
    /// Base colour, linear 0..1 (canopy / blob / roof).
    pub color: [f32; 3],
    /// Kind-specific: trunk radius (tree), burial factor (blob), yaw (building).
    pub p0: f64,
    /// Texture noise amplitude 0..1 (tree canopy, blob); unused for buildings.
    pub p1: f64,
    /// Ellipsoid centre height (tree canopy, blob), m.
    pub cz: f64,
    /// `cos(yaw)`, `sin(yaw)` (buildings; 1, 0 otherwise).
    pub cos_yaw: f64,
    pub sin_yaw: f64,
    /// Axis-aligned footprint `[x_min, y_min, x_max, y_max]`, m.
    pub bbox: [f64; 4],
    /// Vertical extent `[z_min, z_max]`, m.
    pub zr: [f64; 2],
    /// Per-object noise seed (a hash of the position, so the same tree looks the same in two
    /// scenes whose object lists differ).
    pub seed: u32,
    /// Tree crowns: clumps as spheres `[cx, cy, cz, radius]` in the crown's normalised frame
    /// (`(p − centre) / (a, a, b)`, where the crown is the unit sphere); clump 0 is the core.
    pub clumps: [[f32; 4]; CLUMPS],
}

/// Spheres per tree crown (a core and the clumps around it).
pub const CLUMPS: usize = 9;

/// Crown clumps for lumpiness `p1` (0 = a plain ellipsoid) and seed.
fn crown_clumps(p1: f64, seed: u32) -> [[f32; 4]; CLUMPS] {
    let mut out = [[0.0f32, 0.0, 0.0, 1.0]; CLUMPS];
    if p1 <= 0.0 {
        return out;
    }
    let rnd = |k: u32| noise::hash_unit(seed.wrapping_add(k.wrapping_mul(0x68e3_1da4))) as f64;
    out[0][3] = (1.0 - 0.42 * p1) as f32;
    let yaw = rnd(1) * std::f64::consts::TAU;
    let n = (CLUMPS - 1) as f64;
    for k in 1..CLUMPS {
        let i = (k - 1) as f64;
        // Fibonacci-like spiral over the crown, biased to its upper part, jittered.
        let z = (0.92 - 1.35 * (i + 0.5) / n + 0.12 * (rnd(10 + k as u32) - 0.5)).clamp(-0.6, 0.95);
        let phi = yaw + i * 2.399_963 + 0.6 * (rnd(30 + k as u32) - 0.5);
        let rxy = (1.0 - z * z).sqrt();
        let rho = (0.5 - 0.16 * p1) * (0.85 + 0.3 * rnd(50 + k as u32));
        let dist = 1.0 - rho;
        out[k] = [(dist * rxy * phi.cos()) as f32, (dist * rxy * phi.sin()) as f32, (dist * z) as f32, rho as f32];
    }
    out
}

impl Object {
    /// Horizontal bounding radius about `(x, y)`, m.
    pub fn radius(&self) -> f64 {
        match self.kind {
            Kind::Tree => self.a.max(self.p0),
            Kind::Blob => self.a,
            Kind::Building => (self.a * self.a + self.b * self.b).sqrt(),
        }
    }
}

/// How far trunks and walls reach below `z_base`, so that sloped ground shows no gap under them.
pub const FOOTING: f64 = 1.0;

impl Object {
    /// Parse and validate one row of the `objects` array (`index` for messages).
    pub fn from_row(row: &[f32], index: usize) -> Result<Self> {
        let bad = |msg: String| BevlocError::value("objects", format!("row {index}: {msg}"));
        if let Some(k) = row.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("column {k} is not finite ({})", row[k])));
        }
        let v: Vec<f64> = row.iter().map(|&x| x as f64).collect();
        let kind = match row[0] {
            k if k == 0.0 => Kind::Tree,
            k if k == 1.0 => Kind::Blob,
            k if k == 2.0 => Kind::Building,
            k => return Err(bad(format!("kind must be 0 (tree), 1 (bush/rock) or 2 (building), got {k}"))),
        };
        let (x, y, z_base, a, b, h) = (v[1], v[2], v[3], v[4], v[5], v[6]);
        let color = [row[7], row[8], row[9]];
        let (p0, p1) = (v[10], v[11]);
        if a <= 0.0 || b <= 0.0 {
            return Err(bad(format!("semi-axes / half-extents a, b must be > 0, got a={a}, b={b}")));
        }
        if h < 0.0 {
            return Err(bad(format!("height h must be >= 0, got {h}")));
        }
        if color.iter().any(|c| !(0.0..=1.0).contains(c)) {
            return Err(bad(format!("colour must lie in [0, 1], got {color:?}")));
        }
        let (mut cos_yaw, mut sin_yaw) = (1.0, 0.0);
        let (cz, bbox, zr) = match kind {
            Kind::Tree => {
                if p0 < 0.0 || p0 > a {
                    return Err(bad(format!("trunk radius p0 must lie in [0, a={a}], got {p0}")));
                }
                let cz = z_base + h + b;
                (cz, [x - a, y - a, x + a, y + a], [z_base - FOOTING, cz + b])
            }
            Kind::Blob => {
                let cz = z_base + b * p0;
                (cz, [x - a, y - a, x + a, y + a], [cz - b, cz + b])
            }
            Kind::Building => {
                if h <= 0.0 {
                    return Err(bad(format!("building height h must be > 0, got {h}")));
                }
                (cos_yaw, sin_yaw) = (p0.cos(), p0.sin());
                let ex = a * cos_yaw.abs() + b * sin_yaw.abs();
                let ey = a * sin_yaw.abs() + b * cos_yaw.abs();
                (z_base + h, [x - ex, y - ey, x + ex, y + ey], [z_base - FOOTING, z_base + h])
            }
        };
        if matches!(kind, Kind::Tree | Kind::Blob) && !(0.0..=1.0).contains(&p1) {
            return Err(bad(format!("noise amplitude p1 must lie in [0, 1], got {p1}")));
        }
        let seed = noise::hash_unit_u32(row[1].to_bits() ^ noise::hash_unit_u32(row[2].to_bits() ^ 0x5bd1_e995));
        let clumps = if kind == Kind::Tree { crown_clumps(p1, seed) } else { [[0.0, 0.0, 0.0, 1.0]; CLUMPS] };
        Ok(Self { kind, x, y, z_base, a, b, h, color, p0, p1, cz, cos_yaw, sin_yaw, bbox, zr, seed, clumps })
    }
}

/// A uniform 2-D grid over the objects' footprints: each bin lists the objects whose bounding
/// box overlaps it (compressed rows), with the vertical extent of its contents for culling.
#[derive(Debug, Clone)]
pub struct Bins {
    /// South-west corner of bin (0, 0), m.
    pub x0: f64,
    pub y0: f64,
    /// Bin edge length, m.
    pub cell: f64,
    /// Bins along x and y.
    pub nx: usize,
    pub ny: usize,
    /// `start[k]..start[k + 1]` indexes `items` for bin `k = j·nx + i`.
    pub start: Vec<u32>,
    pub items: Vec<u32>,
    /// Per item, the object's `[x, y, r², 0]` with `r` its horizontal bounding radius, for a
    /// cheap ray-line distance test before the exact one (contiguous per bin).
    pub cull: Vec<[f32; 4]>,
    /// Lowest bottom and highest top of the bin's objects (`+inf`, `-inf` when empty).
    pub zmin: Vec<f32>,
    pub zmax: Vec<f32>,
    /// Highest object top, m (`-inf` without objects).
    pub top: f64,
}

impl Bins {
    /// Bin `objects` on a grid with cells of about `cell` metres.
    pub fn build(objects: &[Object], cell: f64) -> Self {
        if objects.is_empty() {
            return Self { x0: 0.0, y0: 0.0, cell, nx: 0, ny: 0, start: vec![0], items: vec![], cull: vec![], zmin: vec![], zmax: vec![], top: f64::NEG_INFINITY };
        }
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for o in objects {
            lo = [lo[0].min(o.bbox[0]), lo[1].min(o.bbox[1])];
            hi = [hi[0].max(o.bbox[2]), hi[1].max(o.bbox[3])];
        }
        let nx = (((hi[0] - lo[0]) / cell).floor() as usize + 1).min(1 << 14);
        let ny = (((hi[1] - lo[1]) / cell).floor() as usize + 1).min(1 << 14);
        // Recompute the cell so that the grid covers everything even when capped.
        let cell = cell.max((hi[0] - lo[0]) / nx as f64 * 1.000001).max((hi[1] - lo[1]) / ny as f64 * 1.000001);
        let range = |o: &Object| {
            let i0 = ((o.bbox[0] - lo[0]) / cell).floor().max(0.0) as usize;
            let j0 = ((o.bbox[1] - lo[1]) / cell).floor().max(0.0) as usize;
            let i1 = (((o.bbox[2] - lo[0]) / cell).floor() as usize).min(nx - 1);
            let j1 = (((o.bbox[3] - lo[1]) / cell).floor() as usize).min(ny - 1);
            (i0, j0, i1, j1)
        };
        let mut count = vec![0u32; nx * ny + 1];
        for o in objects {
            let (i0, j0, i1, j1) = range(o);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    count[j * nx + i + 1] += 1;
                }
            }
        }
        for k in 1..count.len() {
            count[k] += count[k - 1];
        }
        let start = count;
        let mut fill = start.clone();
        let mut items = vec![0u32; *start.last().unwrap_or(&0) as usize];
        let mut cull = vec![[0.0f32; 4]; items.len()];
        let mut zmin = vec![f32::INFINITY; nx * ny];
        let mut zmax = vec![f32::NEG_INFINITY; nx * ny];
        for (idx, o) in objects.iter().enumerate() {
            let (i0, j0, i1, j1) = range(o);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let k = j * nx + i;
                    items[fill[k] as usize] = idx as u32;
                    let r = o.radius() * 1.001 + 1e-3;
                    cull[fill[k] as usize] = [o.x as f32, o.y as f32, (r * r) as f32, 0.0];
                    fill[k] += 1;
                    zmin[k] = zmin[k].min(o.zr[0] as f32);
                    zmax[k] = zmax[k].max(o.zr[1] as f32);
                }
            }
        }
        let top = objects.iter().map(|o| o.zr[1]).fold(f64::NEG_INFINITY, f64::max);
        Self { x0: lo[0], y0: lo[1], cell, nx, ny, start, items, cull, zmin, zmax, top }
    }

    /// The objects of bin `(i, j)`.
    #[inline]
    pub fn bin(&self, i: usize, j: usize) -> &[u32] {
        let k = j * self.nx + i;
        &self.items[self.start[k] as usize..self.start[k + 1] as usize]
    }

    /// The objects of bin `(i, j)` with their culling records.
    #[inline]
    pub fn bin_cull(&self, i: usize, j: usize) -> (&[u32], &[[f32; 4]]) {
        let k = j * self.nx + i;
        let r = self.start[k] as usize..self.start[k + 1] as usize;
        (&self.items[r.clone()], &self.cull[r])
    }
}

/// Lighting of one "day": sky colour at the horizon, unit vector towards the sun, ambient term,
/// and the haze extinction coefficient.
#[derive(Debug, Clone, Copy)]
pub struct Lighting {
    /// Sky colour at the horizon (0..1 RGB); also the colour distant surfaces fade to.
    pub sky: [f32; 3],
    /// Unit vector pointing to the sun (world ENU).
    pub sun: [f64; 3],
    /// Ambient (sky) light factor.
    pub ambient: f32,
    /// Haze extinction, 1/m (`1 − exp(−haze·d)` of the sky colour is mixed in at distance `d`).
    pub haze: f32,
    /// Amplitude of the procedural ground detail (brightness grain and green/brown shift) added
    /// on top of the albedo: 1 for the procedural world's coarse land cover, less for a real
    /// orthophoto that carries its own texture.
    pub ground_detail: f32,
}

impl Default for Lighting {
    fn default() -> Self {
        let s = [0.35f64, -0.45, 0.82];
        let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        Self { sky: [0.62, 0.72, 0.86], sun: [s[0] / n, s[1] / n, s[2] / n], ambient: 0.35, haze: 0.006, ground_detail: 1.0 }
    }
}

impl Lighting {
    /// Validate and normalise.
    pub fn new(sky: [f32; 3], sun: [f64; 3], ambient: f32, haze: f32) -> Result<Self> {
        if sky.iter().any(|c| !c.is_finite() || !(0.0..=1.0).contains(c)) {
            return Err(BevlocError::value("sky", format!("colour components must lie in [0, 1], got {sky:?}")));
        }
        let n = (sun[0] * sun[0] + sun[1] * sun[1] + sun[2] * sun[2]).sqrt();
        if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
            return Err(BevlocError::value("sun_dir", format!("must be a unit vector, got {sun:?} (norm {n})")));
        }
        if !ambient.is_finite() || !(0.0..=2.0).contains(&ambient) {
            return Err(BevlocError::value("ambient", format!("must lie in [0, 2], got {ambient}")));
        }
        if !haze.is_finite() || haze < 0.0 {
            return Err(BevlocError::value("haze", format!("must be finite and >= 0, got {haze}")));
        }
        Ok(Self { sky, sun: [sun[0] / n, sun[1] / n, sun[2] / n], ambient, haze, ground_detail: 1.0 })
    }

    /// The same lighting with ground detail amplitude `amp` (in `[0, 1]`).
    pub fn with_ground_detail(mut self, amp: f32) -> Result<Self> {
        if !amp.is_finite() || !(0.0..=1.0).contains(&amp) {
            return Err(BevlocError::value("ground_detail", format!("must lie in [0, 1], got {amp}")));
        }
        self.ground_detail = amp;
        Ok(self)
    }
}

/// Everything a render reads. Immutable once built, shared by all render threads.
#[derive(Debug, Clone)]
pub struct Scene {
    pub terrain: Terrain,
    pub albedo: Raster<u8, 3>,
    /// Direct-sun multiplier on the ground (1 = lit); `None` = everywhere lit.
    pub shadow: Option<Raster<f32, 1>>,
    pub objects: Vec<Object>,
    pub bins: Bins,
    pub light: Lighting,
}

/// A raster handed in north-up, with its resolution (for `Scene::new`).
pub struct RasterIn<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub res: f64,
}

fn check_res(arg: &str, res: f64) -> Result<()> {
    if !res.is_finite() || res <= 0.0 {
        return Err(BevlocError::value(arg, format!("resolution must be finite and > 0, got {res}")));
    }
    Ok(())
}

impl Scene {
    /// Validate the inputs and build the acceleration structures.
    ///
    /// * `height`: terrain heights (m), north-up, `res` m per sample.
    /// * `albedo`: RGB uint8, north-up, `(rows, cols, 3)` in `data`.
    /// * `objects`: `N × 12` rows (see [`OBJECT_COLS`]).
    /// * `shadow`: optional direct-sun multiplier in `[0, 1]`, north-up.
    pub fn new(
        height: RasterIn<'_, f32>,
        albedo: RasterIn<'_, u8>,
        objects: &[f32],
        shadow: Option<RasterIn<'_, f32>>,
        light: Lighting,
    ) -> Result<Self> {
        check_res("height_res", height.res)?;
        check_res("albedo_res", albedo.res)?;
        if height.rows == 0 || height.cols == 0 {
            return Err(BevlocError::empty("height"));
        }
        if albedo.rows == 0 || albedo.cols == 0 {
            return Err(BevlocError::empty("albedo"));
        }
        if let Some(k) = height.data.iter().position(|v| !v.is_finite()) {
            let (r, c) = (k / height.cols, k % height.cols);
            return Err(BevlocError::value("height", format!("must be finite, got {} at [{r}, {c}]", height.data[k])));
        }
        if objects.len() % OBJECT_COLS != 0 {
            return Err(BevlocError::shape("objects", "(N, 12)", format!("{} values", objects.len())));
        }
        let shadow = match shadow {
            None => None,
            Some(s) => {
                check_res("shadow_res", s.res)?;
                if s.rows == 0 || s.cols == 0 {
                    return Err(BevlocError::empty("shadow"));
                }
                if let Some(k) = s.data.iter().position(|v| !(0.0..=1.0).contains(v)) {
                    let (r, c) = (k / s.cols, k % s.cols);
                    return Err(BevlocError::value("shadow", format!("must lie in [0, 1], got {} at [{r}, {c}]", s.data[k])));
                }
                Some(Raster::<f32, 1>::from_north_up(s.data, s.rows, s.cols, s.res))
            }
        };
        let objects = objects
            .chunks_exact(OBJECT_COLS)
            .enumerate()
            .map(|(i, row)| Object::from_row(row, i))
            .collect::<Result<Vec<_>>>()?;
        let terrain = Terrain::new(&Raster::<f32, 1>::from_north_up(height.data, height.rows, height.cols, height.res));
        let albedo = Raster::<u8, 3>::from_north_up(albedo.data, albedo.rows, albedo.cols, albedo.res);
        let bins = Bins::build(&objects, bin_size(&objects));
        Ok(Self { terrain, albedo, shadow, objects, bins, light })
    }

    /// Terrain height (m) at world `(x, y)`, bilinear, clamped outside the raster.
    #[inline]
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        self.terrain.height_at(x, y)
    }

    /// Direct-sun multiplier on the ground at `(x, y)`.
    #[inline]
    pub fn shadow_at(&self, x: f64, y: f64) -> f32 {
        self.shadow.as_ref().map_or(1.0, |s| s.sample(x, y)[0].clamp(0.0, 1.0))
    }
}

/// A bin size that keeps a few objects per bin: about twice the mean spacing, at least the
/// typical object diameter, within [2, 64] m.
fn bin_size(objects: &[Object]) -> f64 {
    if objects.is_empty() {
        return 8.0;
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut diam = 0.0;
    for o in objects {
        lo = [lo[0].min(o.bbox[0]), lo[1].min(o.bbox[1])];
        hi = [hi[0].max(o.bbox[2]), hi[1].max(o.bbox[3])];
        diam += (o.bbox[2] - o.bbox[0]).max(o.bbox[3] - o.bbox[1]);
    }
    let area = ((hi[0] - lo[0]) * (hi[1] - lo[1])).max(1.0);
    let spacing = (area / objects.len() as f64).sqrt();
    let mean_diam = diam / objects.len() as f64;
    (1.5 * spacing).max(mean_diam).clamp(2.0, 64.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raster_is_north_up_and_bilinear() {
        // 2 rows x 3 cols, row 0 = north.
        let data = [10.0f32, 11.0, 12.0, 0.0, 1.0, 2.0];
        let r = Raster::<f32, 1>::from_north_up(&data, 2, 3, 2.0);
        // South-west sample (row 1, col 0) sits at (1, 1).
        assert_eq!(r.sample(1.0, 1.0)[0], 0.0);
        // North-east sample (row 0, col 2) at (5, 3).
        assert_eq!(r.sample(5.0, 3.0)[0], 12.0);
        // Half way between rows and columns 0 and 1.
        assert!((r.sample(2.0, 2.0)[0] - 5.5).abs() < 1e-6);
        // Clamped outside.
        assert_eq!(r.sample(-50.0, -50.0)[0], 0.0);
        assert_eq!(r.sample(50.0, 50.0)[0], 12.0);
    }

    #[test]
    fn objects_are_validated_and_binned() {
        let tree = [0.0f32, 10.0, 10.0, 0.0, 2.0, 3.0, 4.0, 0.2, 0.5, 0.2, 0.3, 0.5];
        let o = Object::from_row(&tree, 0).unwrap();
        assert_eq!(o.kind, Kind::Tree);
        assert_eq!(o.cz, 7.0);
        assert_eq!(o.zr[1], 10.0);
        let mut bad = tree;
        bad[0] = 5.0;
        assert!(Object::from_row(&bad, 3).unwrap_err().to_string().contains("row 3"));
        bad = tree;
        bad[4] = f32::NAN;
        assert!(Object::from_row(&bad, 0).unwrap_err().to_string().contains("not finite"));
        let objs: Vec<Object> = (0..50)
            .map(|k| {
                let mut row = tree;
                row[1] = (k % 10) as f32 * 7.0;
                row[2] = (k / 10) as f32 * 7.0;
                Object::from_row(&row, k).unwrap()
            })
            .collect();
        let bins = Bins::build(&objs, 5.0);
        // Every object is listed in the bin that contains its centre.
        for (k, o) in objs.iter().enumerate() {
            let i = ((o.x - bins.x0) / bins.cell).floor() as usize;
            let j = ((o.y - bins.y0) / bins.cell).floor() as usize;
            assert!(bins.bin(i, j).contains(&(k as u32)));
        }
    }
}
