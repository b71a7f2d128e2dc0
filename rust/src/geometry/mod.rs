//! Geometry kernels: depth unprojection, grid transforms and voxel indices, per-voxel mean with
//! pillar max-pooling into a BEV, and SE(2) warping / temporal stacking of BEVs.
//!
//! * [`camera`]: intrinsics validation and `unproject` (camera optical frame).
//! * [`se`]: SE(3) `T_target_source` validation, SE(2) poses, `relative_poses`.
//! * [`grid`]: the voxel grid (grid frame = robot body frame, FLU) and flat voxel indices.
//! * [`voxel`]: camera-frame points -> voxel indices.
//! * [`pool`]: per-voxel mean + pillar max -> BEV; sorted segments for the torch path.
//! * [`warp`]: bilinear SE(2) warp of a BEV and the temporal stack.
//! * `taps` (private): the warp's per-plane kernel (bilinear taps, row by row, and their sampling).
//! * [`lift`]: the fused depth + features -> BEV path.

pub mod camera;
pub mod grid;
pub mod lift;
pub mod pool;
pub mod se;
mod taps;
pub mod voxel;
pub mod warp;

pub use camera::{unproject, DepthImage, DepthRange, Intrinsics, Unprojected};
pub use grid::GridSpec;
pub use lift::lift_bev;
pub use pool::{pool_bev, voxel_segments, Bev, Features, Segments};
pub use se::{relative_poses, wrap_angle, Rigid3, Se2};
pub use voxel::voxelize;
pub use warp::{temporal_stack, temporal_stack_into, warp_bev, BevStack, PlaneGrid};
