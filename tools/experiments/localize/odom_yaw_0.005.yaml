fusion:
  odom_sigma_yaw_per_m: 0.005
