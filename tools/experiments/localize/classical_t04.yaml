# An experiment (2026-12-21), not a default: the classical softmax temperature doubled (0.02 -> 0.04).
#   python tools/real_dev_localize.py data/real --out out/rd_classical_t04 --mode classical --config tools/experiments/localize/classical_t04.yaml
# Real development places (17 trajectories, GPS first): pooled APE 2.78 m against 2.69 m at 0.02,
# accepted beyond 3 sigma 10.8 % (11.8 % at 0.02), 3 trajectories worse than odometry (2 at 0.02).
classical:
  temperature: 0.04
