# Innovation scaling off (`fusion.innovation_window: 0`) in the combined mode, whose default is 20
# (COMBINED_INNOVATION_WINDOW). `python tools/real_dev_localize.py data/real --out DIR --mode combined
# --config THIS_FILE` (classical + the shipped dense model, GPS first, 17 development drives):
# pooled APE 2.04 m against 1.65 m with the default, 1 drive worse than odometry against 0, 6.2 % of
# the accepted registrations beyond 3 sigma against 3.0 %. Not adopted.
fusion:
  innovation_window: 0
