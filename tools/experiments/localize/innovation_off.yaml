# Innovation scaling off (`fusion.innovation_window: 0`): the combined mode's default is 20
# (COMBINED_INNOVATION_WINDOW). Run on the real development places with
# `python tools/real_dev_localize.py data/real --out DIR --mode combined --config THIS_FILE`.
fusion:
  innovation_window: 0
