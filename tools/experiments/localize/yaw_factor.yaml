learned:
  yaw_factor: true
