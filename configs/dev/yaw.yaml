learned: {yaw_mode: estimate}
fusion: {use_registration_yaw: true}
