# fast: fewer and cheaper registrations, for slow CPUs (the defaults otherwise).
learned:
  yaw_step_deg: 10.0      # 7 scanned yaws instead of 13 (+-30 deg)
fusion:
  registration_rate_hz: 2.5  # instead of 5
