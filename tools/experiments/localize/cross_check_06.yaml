# A looser cross-check (`fusion.cross_check_probability: 0.6`, d^2 1.83; default 0.8) in the
# combined mode. `python tools/real_dev_localize.py data/real --out DIR --mode combined --config
# THIS_FILE` (17 development drives, GPS first): with the shipped dense model 1.28 m pooled against
# 1.31 m, 1.5 % beyond 3 sigma either way, 0 drives worse than odometry; with the previous dense
# model 1.54 m against 1.59 m, 2.4 % against 2.8 %, but riverside_42 worse than odometry (2.79
# against 1.75 m). Not adopted.
fusion:
  cross_check_probability: 0.6
