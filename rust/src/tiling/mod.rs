//! Aerial-map tiling kernels: rotated chips at (u, v, yaw), grids of map-aligned cells over a
//! local crop, crop rotation. They read only the pixels they need — the cost of a chip is its
//! own S x S samples, never a warp of the whole map.
//!
//! # Chip layout (the BEV layout of `lib.rs`)
//! A chip of size `S` at pixel centre `(cu, cv)`, heading `yaw` (counter-clockwise from east) and
//! `scale` (map pixels per chip pixel) is an `(S, S, C)` array; `chip[i, j]` is the map sampled
//! at the body-frame point (FLU, in map pixels)
//! `x = (i + 0.5 - S/2) * scale`, `y = (j + 0.5 - S/2) * scale`.
//! Its world (ENU) offset is `R(yaw) [x, y]`; since image rows grow southwards the sample
//! position is `u = cu + east`, `v = cv - north`. At `yaw = 0`, `i` runs east and `j` north; at
//! `yaw = pi/2`, `i` runs north and `j` west. `i` is always "forward", `j` "left".
//!
//! # Sampling and validity
//! Bilinear interpolation between the four pixel centres around `(u, v)`. A sample is valid when
//! its footprint lies inside the image, i.e. `0 <= u <= W - 1` and `0 <= v <= H - 1`; an
//! invalid sample is written as 0 with `valid = false`. Nothing outside the image is ever read.

mod cells;
mod chips;
mod image;
mod lanes;

pub use cells::{cell_grid, extract_cells, CellGrid, Cells};
pub use chips::{extract_chips, rotate_crop, Chips};
pub use image::{ImageView, Sample};
pub use lanes::Lanes;

#[cfg(test)]
mod tests;
