# the defaults of session 5 (before the unobserved-axis test, the learned yaw factor and the looser odometry heading model)
learned:
  ridge_ratio: 0.0
  yaw_factor: false
fusion:
  odom_sigma_yaw_per_m: 0.002
