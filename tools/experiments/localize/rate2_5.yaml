fusion:
  registration_rate_hz: 2.5
