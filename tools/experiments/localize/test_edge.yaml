learned: {yaw_mode: test, yaw_range_deg: 20.0, yaw_step_deg: 10.0, reject_edge_peak: true}
