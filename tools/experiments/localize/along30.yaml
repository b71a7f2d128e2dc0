# the session 5 defaults with a 30 m along-track covariance floor (registrations constrain the position across the heading only)
learned:
  ridge_ratio: 0.0
  yaw_factor: false
  along_track_floor_m: 30.0
  max_sigma_m: 31.0
fusion:
  odom_sigma_yaw_per_m: 0.002
