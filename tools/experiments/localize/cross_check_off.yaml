# The cross-check off (`fusion.cross_check_probability: null`; default 0.8) in the combined mode.
# `python tools/real_dev_localize.py data/real --out DIR --mode combined --config THIS_FILE`
# (classical + the shipped dense model, GPS first, 17 development drives): pooled APE 1.40 m against
# 1.31 m with the default, 0 drives worse than odometry either way, 1.6 % of the accepted
# registrations beyond 3 sigma against 1.5 %. With the previous dense model: 1.65 m against 1.59 m,
# 3.0 % against 2.8 % (README "Modes on real imagery").
fusion:
  cross_check_probability: null
