//! The grid of map-aligned cells tiling a local crop (the paper's coarse matching: a crop of
//! `S_crop` pixels split into non-intersecting cells of `S_cell` pixels).
//!
//! # Definition
//! The crop is the axis-aligned `S_crop x S_crop` window centred at `center` (pixel edges at
//! `center ± S_crop / 2`). Along each axis it holds `n = floor((S_crop - S_cell) / stride) + 1`
//! cells of `S_cell` pixels spaced `stride` pixels apart (`stride = S_cell`: touching,
//! non-intersecting cells, `n = floor(S_crop / S_cell)`; e.g. 378 / 32 -> 11). The block of cells
//! is centred in the crop, so `center` is the centre of the block; the leftover
//! `S_crop - (n - 1) stride - S_cell` pixels are split evenly between the two sides.
//!
//! Cell `(a, b)` (`a` east, `b` north, both `0..n`) is centred at the body offset
//! `x = (a - (n - 1) / 2) stride` east, `y = (b - (n - 1) / 2) stride` north, i.e. at pixel
//! `(u, v) = (cu + x, cv - y)`; it is stored at flat index `a * n + b` (row-major over `(a, b)`,
//! the same order as the chip layout at yaw 0). Each cell is the yaw-0 chip of `S_cell` pixels
//! at its centre: cell pixel `[i, j]` runs east with `i` and north with `j`.

use super::chips::{extract_chips, Chips};
use super::image::ImageView;
use super::lanes::Lanes;
use crate::error::{BevlocError, Result};

/// Cell centres of a crop: `centers[a * per_axis + b]` in pixels `(u, v)`.
#[derive(Debug, Clone, PartialEq)]
pub struct CellGrid {
    pub per_axis: usize,
    pub centers: Vec<[f64; 2]>,
}

/// The cells of a crop and their centres (see the module docs for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct Cells {
    pub grid: CellGrid,
    pub chips: Chips,
}

/// The cell centres of the `crop_size` crop at `center` (no image needed).
pub fn cell_grid(center: [f64; 2], crop_size: usize, cell_size: usize, stride: usize) -> Result<CellGrid> {
    if cell_size == 0 {
        return Err(BevlocError::value("cell_size", "must be >= 1 pixel, got 0"));
    }
    if stride == 0 {
        return Err(BevlocError::value("stride", "must be >= 1 pixel, got 0"));
    }
    if crop_size < cell_size {
        return Err(BevlocError::value("crop_size", format!("must be >= cell_size ({cell_size}), got {crop_size}")));
    }
    if !(center[0].is_finite() && center[1].is_finite()) {
        return Err(BevlocError::value("center", format!("not finite: ({}, {})", center[0], center[1])));
    }
    let n = (crop_size - cell_size) / stride + 1;
    let mid = (n as f64 - 1.0) / 2.0;
    let s = stride as f64;
    let mut centers = Vec::with_capacity(n * n);
    for a in 0..n {
        for b in 0..n {
            centers.push([center[0] + (a as f64 - mid) * s, center[1] - (b as f64 - mid) * s]);
        }
    }
    Ok(CellGrid { per_axis: n, centers })
}

/// Sample every cell of the crop at `center` (yaw 0, scale 1). Cells running off the image are
/// padded with 0 and flagged invalid exactly like chips.
pub fn extract_cells<T: Lanes>(
    image: &ImageView<'_, T>,
    center: [f64; 2],
    crop_size: usize,
    cell_size: usize,
    stride: usize,
) -> Result<Cells> {
    let grid = cell_grid(center, crop_size, cell_size, stride)?;
    let yaws = vec![0.0; grid.centers.len()];
    let chips = extract_chips(image, &grid.centers, &yaws, cell_size, 1.0)?;
    Ok(Cells { grid, chips })
}
