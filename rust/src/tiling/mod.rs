//! Aerial-map tiling kernels: rotated chips at (x, y, yaw), grids of cells over a local crop,
//! crop rotation. They read only the pixels they need.
