# paper: the coarse-to-fine matching and fusion as the BEVLoc paper describes them (Klammer and
# Kaess, sections "Coarse to Fine Matching" and the factor graph), without the package's
# beyond-the-paper additions. Meant for the learned mode.
learned:
  coarse: always          # the coarse search over the whole local crop at every registration
  fine_mode: chips        # every fine chip encoded by the fine network
  yaw_mode: test          # rotated chips only reject (the outlier test); the yaw stays the prior's
  yaw_factor: false
  yaw_range_deg: 20.0     # theta in [-20, 20]
  yaw_step_deg: 10.0      # the rotation negatives of training are > 10 deg: +-10, +-20
  ridge_ratio: 0.0        # no unobserved-axis test
  min_peak_margin: 0.0    # no second-mode test
  max_sigma_m: .inf       # no spread test
fusion:
  confirm_travel_m: 0.0          # no motion confirmation
  gate_probability: null         # no Mahalanobis gate: a registration the matcher accepts is used
  robust_kernel: null            # Gaussian registration factors
  use_registration_yaw: false    # registrations are position fixes
