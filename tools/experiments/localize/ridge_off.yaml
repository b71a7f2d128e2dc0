# defaults, but without the unobserved-axis test
learned:
  ridge_ratio: 0.0
