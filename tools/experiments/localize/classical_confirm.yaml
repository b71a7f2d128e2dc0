fusion:
  confirm_travel_m: 5.0
