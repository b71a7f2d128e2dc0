# the session 5 defaults plus the unobserved-axis test and the learned yaw factor
learned:
  ridge_ratio: 0.5
  yaw_factor: true
fusion:
  odom_sigma_yaw_per_m: 0.002
