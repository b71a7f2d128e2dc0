//! Correlation scanning over (x, y, yaw): chip and dense modes, softmax, peaks, weighted mean and
//! covariance of the volume.
