//! Geometry kernels: depth unprojection, grid transforms and voxel indices, per-voxel mean with
//! pillar max-pooling into a BEV, and SE(2) warping / temporal stacking of BEVs.
