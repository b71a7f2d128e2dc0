# An experiment (2026-12-21), not a default: ClassicalConfig.covariance_scale 4 (the volume's
# position covariance x4, the mean unchanged). Chosen because on the 0.02 runs x4 would have put
# 1.8 % of the accepted registrations beyond 3 sigma instead of 12.8 %.
#   python tools/real_dev_localize.py data/real --out out/rd_classical_cov4 --mode classical --config tools/experiments/localize/classical_cov4.yaml
# Real development places (17 trajectories, GPS first): pooled APE 3.24 m against 2.69 m, accepted
# beyond 3 sigma 10.7 %: the wider covariances let the gate accept the wrong registrations it used
# to refuse, so the share does not fall as the static estimate said. Not adopted.
classical:
  covariance_scale: 4.0
