learned: {yaw_range_deg: 40.0}
