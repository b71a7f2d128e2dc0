# defaults, but without the learned yaw factor and the unobserved-axis test
learned:
  ridge_ratio: 0.0
  yaw_factor: false
