fusion:
  confirm_travel_m: 0.0
