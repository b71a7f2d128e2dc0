# An experiment (2026-12-21), not a default: the classical softmax temperature x4 (0.02 -> 0.08).
#   python tools/real_dev_localize.py data/real --out out/rd_classical_t08 --mode classical --config tools/experiments/localize/classical_t08.yaml
# Real development places (17 trajectories, GPS first): pooled APE 1.98 m against 2.69 m at 0.02,
# accepted beyond 3 sigma 2.3 % (11.8 %), still 2 trajectories worse than odometry. But the softmax
# mean blurs: the median registration error grows 0.93 -> 1.20 m and the places that were already
# good get worse (palm_springs_47 0.39 -> 0.76 m, vienna 0.99 -> 2.55 m, claremont_57 2.12 -> 3.04 m);
# the pooled gain is three failures (claremont_43, long_beach_47, santa_monica_42) that happen to
# land differently. 0.04 is worse than both, so the response is not smooth: not adopted.
classical:
  temperature: 0.08
