//! Pinhole intrinsics and depth unprojection into the camera optical frame (x right, y down,
//! z forward).
//!
//! Depth is in metres along the optical axis (`z`, not ray length). A 16-bit millimetre image
//! (ROS `16UC1`) is converted by the caller (`depth_mm as f32 / 1000`, 0 -> invalid). A depth is
//! valid when it is finite, `> 0` and inside `[min_depth, max_depth]`.
//!
//! With a stride `s` (features at 1/s resolution) feature cell `(u', v')` uses pixel
//! `(u, v) = (s·u' + s/2, s·v' + s/2)` (integer division): the ray through that pixel's centre
//! with that pixel's depth.

use rayon::prelude::*;

use crate::error::{BevlocError, Result};

/// Validated pinhole intrinsics `K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]` (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub skew: f64,
}

impl Intrinsics {
    /// Check `K` (row-major 3x3): finite, `fx, fy > 0`, `K[1][0] = 0`, last row `[0, 0, 1]`.
    pub fn from_matrix(k: [[f64; 3]; 3]) -> Result<Self> {
        if !k.iter().flatten().all(|v| v.is_finite()) {
            return Err(BevlocError::value("K", format!("intrinsics must be finite, got {k:?}")));
        }
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) {
            return Err(BevlocError::value("K", format!("fx = K[0,0] and fy = K[1,1] must be > 0, got fx = {}, fy = {}", k[0][0], k[1][1])));
        }
        if k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return Err(BevlocError::value("K", format!("expected K[1,0] = 0 and last row [0, 0, 1], got K[1,0] = {}, last row {:?}", k[1][0], k[2])));
        }
        Ok(Self { fx: k[0][0], fy: k[1][1], cx: k[0][2], cy: k[1][2], skew: k[0][1] })
    }

    /// Normalised ray `(x_n, y_n)` of pixel `(u, v)`: `y_n = (v - cy) / fy`,
    /// `x_n = (u - cx - skew · y_n) / fx` (one division, so a tiny `fx` gives an infinite ray,
    /// never `inf - inf`); the point at depth `z` is `(x_n z, y_n z, z)`.
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> (f64, f64) {
        let yn = (v - self.cy) / self.fy;
        ((u - self.cx - self.skew * yn) / self.fx, yn)
    }

    /// The 3-D point (camera optical frame) of pixel `(u, v)` at depth `z`, computed in f64 and
    /// rounded once to f32.
    #[inline]
    pub fn unproject_pixel(&self, u: f64, v: f64, z: f64) -> [f32; 3] {
        let (xn, yn) = self.ray(u, v);
        point(xn, yn, z)
    }
}

#[inline(always)]
fn point(xn: f64, yn: f64, z: f64) -> [f32; 3] {
    [(xn * z) as f32, (yn * z) as f32, z as f32]
}

/// The rays of every feature cell, factored into per-column and per-row terms (one division per
/// cell): `x_n = (col[u'] - row_skew[v']) / fx`, `y_n = row[v']`, bit-identical to [`Intrinsics::ray`].
#[derive(Debug, Clone)]
pub struct CellRays {
    col: Vec<f64>,      // u - cx per feature column
    row: Vec<f64>,      // y_n per feature row
    row_skew: Vec<f64>, // skew · y_n per feature row
    fx: f64,
}

impl CellRays {
    pub fn new(depth: &DepthImage, k: &Intrinsics) -> Self {
        let (rows, cols) = depth.cells();
        let col = (0..cols).map(|uc| depth.pixel_of_cell(uc, 0).0 as f64 - k.cx).collect();
        let row: Vec<f64> = (0..rows).map(|vc| (depth.pixel_of_cell(0, vc).1 as f64 - k.cy) / k.fy).collect();
        let row_skew = row.iter().map(|yn| k.skew * yn).collect();
        Self { col, row, row_skew, fx: k.fx }
    }

    /// Point of feature cell `(u', v')`, or `None` when its depth is invalid.
    #[inline]
    pub fn cell_point(&self, depth: &DepthImage, range: &DepthRange, uc: usize, vc: usize) -> Option<[f32; 3]> {
        let (u, v) = depth.pixel_of_cell(uc, vc);
        let z = depth.data[v * depth.width + u];
        range.is_valid(z).then(|| point((self.col[uc] - self.row_skew[vc]) / self.fx, self.row[vc], z as f64))
    }
}

/// Depth validity: finite, `> 0`, inside `[min_depth, max_depth]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthRange {
    pub min: f32,
    pub max: f32,
}

impl DepthRange {
    /// `min_depth` must not be NaN, `max_depth` not NaN, and `min_depth <= max_depth`
    /// (`max_depth = inf` keeps every finite depth).
    pub fn new(min_depth: f64, max_depth: f64) -> Result<Self> {
        if min_depth.is_nan() || max_depth.is_nan() || min_depth > max_depth {
            return Err(BevlocError::value("min_depth", format!("need min_depth <= max_depth (not NaN), got min_depth = {min_depth}, max_depth = {max_depth}")));
        }
        Ok(Self { min: min_depth as f32, max: max_depth as f32 })
    }

    #[inline]
    pub fn is_valid(&self, z: f32) -> bool {
        z.is_finite() && z > 0.0 && z >= self.min && z <= self.max
    }
}

/// A depth image (row-major `H × W`, metres) and the sampling stride.
#[derive(Debug, Clone, Copy)]
pub struct DepthImage<'a> {
    pub data: &'a [f32],
    pub height: usize,
    pub width: usize,
    pub stride: usize,
}

impl<'a> DepthImage<'a> {
    /// Validate extents and stride (`1 <= stride <= min(H, W)`).
    pub fn new(data: &'a [f32], height: usize, width: usize, stride: i64) -> Result<Self> {
        if height == 0 || width == 0 {
            return Err(BevlocError::empty("depth"));
        }
        if data.len() != height * width {
            return Err(BevlocError::shape("depth", format!("{} values for ({height}, {width})", height * width), data.len().to_string()));
        }
        if stride < 1 || stride as usize > height.min(width) {
            return Err(BevlocError::value("stride", format!("must be in [1, min(H, W) = {}], got {stride}", height.min(width))));
        }
        Ok(Self { data, height, width, stride: stride as usize })
    }

    /// Extents `(H // s, W // s)` of the feature map this depth serves.
    #[inline]
    pub fn cells(&self) -> (usize, usize) {
        (self.height / self.stride, self.width / self.stride)
    }

    /// Pixel `(u, v)` sampled for feature cell `(u', v')`.
    #[inline]
    pub fn pixel_of_cell(&self, uc: usize, vc: usize) -> (usize, usize) {
        (self.stride * uc + self.stride / 2, self.stride * vc + self.stride / 2)
    }

}

/// Unprojected points `(H', W', 3)` row-major (NaN where invalid) and the validity mask `(H', W')`.
#[derive(Debug, Clone, PartialEq)]
pub struct Unprojected {
    pub points: Vec<f32>,
    pub valid: Vec<bool>,
    pub rows: usize,
    pub cols: usize,
}

/// Unproject every feature cell of `depth` (parallel over rows).
pub fn unproject(depth: &DepthImage, k: &Intrinsics, range: &DepthRange) -> Result<Unprojected> {
    let (rows, cols) = depth.cells();
    let mut points = vec![f32::NAN; rows * cols * 3];
    let mut valid = vec![false; rows * cols];
    let rays = CellRays::new(depth, k);
    crate::parallel::install("unproject", || {
        points.par_chunks_mut(cols * 3).zip(valid.par_chunks_mut(cols)).enumerate().for_each(|(vc, (prow, vrow))| {
            for uc in 0..cols {
                if let Some(p) = rays.cell_point(depth, range, uc, vc) {
                    prow[3 * uc..3 * uc + 3].copy_from_slice(&p);
                    vrow[uc] = true;
                }
            }
        });
        Ok(())
    })?;
    Ok(Unprojected { points, valid, rows, cols })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics::from_matrix([[100.0, 0.0, 2.0], [0.0, 50.0, 1.0], [0.0, 0.0, 1.0]]).unwrap()
    }

    #[test]
    fn pixels_unproject_to_hand_computed_points() {
        // 3 x 4 image; pixel (u=3, v=0) at z = 2: X = (3-2)*2/100, Y = (0-1)*2/50.
        let mut d = vec![1.0f32; 12];
        d[3] = 2.0;
        d[5] = f32::NAN; // (u=1, v=1)
        d[6] = 0.0; // (u=2, v=1)
        d[7] = f32::INFINITY; // (u=3, v=1)
        let img = DepthImage::new(&d, 3, 4, 1).unwrap();
        let out = unproject(&img, &k(), &DepthRange::new(0.0, f64::INFINITY).unwrap()).unwrap();
        assert_eq!((out.rows, out.cols), (3, 4));
        assert_eq!(&out.points[9..12], &[0.02, -0.04, 2.0]);
        assert!(out.valid[3] && !out.valid[5] && !out.valid[6] && !out.valid[7] && out.valid[4]);
        assert!(out.points[15..24].iter().all(|v| v.is_nan()));
        // Pixel (u=0, v=1) at depth 1: X = (0-2)/100, Y = 0.
        assert_eq!(&out.points[12..15], &[-0.02, 0.0, 1.0]);
    }

    #[test]
    fn skew_is_used() {
        let k = Intrinsics::from_matrix([[100.0, 10.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 1.0]]).unwrap();
        // u = fx X/Z + s Y/Z: X = 1, Y = 1, Z = 1 -> u = 110, v = 100.
        let p = k.unproject_pixel(110.0, 100.0, 1.0);
        assert!((p[0] - 1.0).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6);
        // The factored per-cell rays give the same bits as the direct formula.
        let d = vec![2.5f32; 6 * 8];
        let img = DepthImage::new(&d, 6, 8, 2).unwrap();
        let rays = CellRays::new(&img, &k);
        let range = DepthRange::new(0.0, f64::INFINITY).unwrap();
        for vc in 0..3 {
            for uc in 0..4 {
                let (u, v) = img.pixel_of_cell(uc, vc);
                assert_eq!(rays.cell_point(&img, &range, uc, vc), Some(k.unproject_pixel(u as f64, v as f64, 2.5)));
            }
        }
    }

    #[test]
    fn stride_samples_the_centre_pixel_and_range_filters() {
        let d: Vec<f32> = (0..16).map(|i| 1.0 + i as f32).collect(); // 4 x 4
        let img = DepthImage::new(&d, 4, 4, 2).unwrap();
        let out = unproject(&img, &k(), &DepthRange::new(5.0, 12.0).unwrap()).unwrap();
        assert_eq!((out.rows, out.cols), (2, 2));
        // Cells sample pixels (1,1) (3,1) (1,3) (3,3): depths 6, 8, 14, 16.
        assert_eq!(out.valid, vec![true, true, false, false]);
        assert_eq!(out.points[2], 6.0);
        assert_eq!(out.points[5], 8.0);
    }

    #[test]
    fn bad_intrinsics_depth_and_stride_are_typed_errors() {
        let arg = |e: BevlocError| match e {
            BevlocError::Value { arg, .. } => arg,
            BevlocError::Empty { arg } => arg,
            other => panic!("{other:?}"),
        };
        assert_eq!(arg(Intrinsics::from_matrix([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]).unwrap_err()), "K");
        assert_eq!(arg(Intrinsics::from_matrix([[1.0, 0.0, f64::NAN], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]).unwrap_err()), "K");
        assert_eq!(arg(Intrinsics::from_matrix([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 2.0]]).unwrap_err()), "K");
        assert_eq!(arg(DepthImage::new(&[], 0, 4, 1).unwrap_err()), "depth");
        assert_eq!(arg(DepthImage::new(&[1.0; 4], 2, 2, 3).unwrap_err()), "stride");
        assert_eq!(arg(DepthImage::new(&[1.0; 4], 2, 2, 0).unwrap_err()), "stride");
        assert_eq!(arg(DepthRange::new(2.0, 1.0).unwrap_err()), "min_depth");
    }
}
