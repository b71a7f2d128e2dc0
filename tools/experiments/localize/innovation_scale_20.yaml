fusion:
  innovation_window: 20
