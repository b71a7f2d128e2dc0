fusion:
  confirm_travel_m: 8.0
