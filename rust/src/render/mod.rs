//! The synthetic world's renderer: orthographic aerial views and a forward RGB-D camera.
//!
//! A [`Scene`] holds a terrain heightfield, a ground albedo raster, an optional cast-shadow
//! raster and a list of objects (trees, bushes/rocks, buildings), binned on a uniform 2-D grid.
//! [`render_camera`] casts one ray per pixel (terrain: max-pyramid march with exact
//! ray/bilinear-patch hits; objects: analytic ray/cylinder, ray/ellipsoid, ray/box through a 2-D
//! DDA over the bins) and shades hits with albedo × (ambient + Lambert × sun visibility),
//! procedural texture keyed on world position, distance haze and a sky gradient.
//! [`render_ortho`] shades the highest surface under each pixel of a north-up image.
//!
//! World frame: local ENU metres (x east, y north, z up). Rasters are north-up with sample
//! `[r, c]` at `x = (c + 0.5)·res`, `y = (rows − r − 0.5)·res`.
//!
//! Object rows `[kind, x, y, z_base, a, b, h, r, g, b_col, p0, p1]`:
//! * `0` tree: trunk cylinder of radius `p0` from the ground to the canopy base at `z_base + h`;
//!   canopy ellipsoid with horizontal semi-axis `a`, vertical `b`, centred at `z_base + h + b`,
//!   lumpy by `p1` ∈ [0, 1]; trunk colour = colour × 0.45 mixed half-way to a grey-brown bark.
//! * `1` bush/rock: ellipsoid `(a, a, b)` centred at `z_base + b·p0` (rocks ≈ 0.6 and are shaded
//!   as stone when `p0 < 0.7`, bushes ≈ 0.8 as foliage); texture amplitude `p1`.
//! * `2` building: box of half-extents `a` (x), `b` (y), height `h`, yawed by `p0` (rad) about its
//!   centre; roof colour = colour, walls = colour × 0.7.

pub mod noise;
pub mod raycast;
pub mod scene;
pub mod shade;
pub mod terrain;
pub mod view;

pub use scene::{Lighting, RasterIn, Scene, OBJECT_COLS};
pub use view::{heights_at, render_camera, render_ortho, Camera};
