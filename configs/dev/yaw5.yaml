learned: {yaw_mode: estimate, yaw_step_deg: 5.0}
fusion: {use_registration_yaw: true}
