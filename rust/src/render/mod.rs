//! The synthetic world's renderer: orthographic aerial views and a forward RGB-D camera.
