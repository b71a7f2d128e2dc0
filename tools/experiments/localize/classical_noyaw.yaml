fusion: {use_registration_yaw: false}
