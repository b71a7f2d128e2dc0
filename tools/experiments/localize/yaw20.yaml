learned: {yaw_range_deg: 20.0}
