fusion: {use_registration_yaw: true}
