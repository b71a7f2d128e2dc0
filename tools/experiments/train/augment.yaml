# An experiment: fine-tuning the shipped model with photometric augmentation (bevloc.train.augment:
# one colour jitter for the ground frames of a window, an independent one for its aerial side) and
# far offset negatives:
#   bevloc train data/standard --out runs/augment --preset small --config tools/experiments/train/augment.yaml
#   bevloc export runs/augment --out runs/augment.safetensors --data data/standard
# Measured (2026-12-13, 2500 steps, 40 min on 2 CPU cores): validation recall@1/5/10 0.16/0.36/0.65
# (shipped 0.04/0.45/0.63), fine error 2.43 m (shipped 2.25), calibrated temperature 0.005 (the
# grid's smallest). On the development set (tools/experiments/localize/ridge05_yawf.yaml) GPS-first APE pooled
# 10.46 m (1.23, 2.79, 20.68, 0.99) against the shipped model's 5.37 m: not shipped.
train:
  steps: 2500
  batch_size: 4
  warmup_steps: 100
  checkpoint_every: 250
  val_every: 1000
  val_queries: 100
  log_every: 10
  init_from: python/bevloc/models/default-small.safetensors
mining:
  n_offsets: 8
  n_rot: 6
  far_offsets: 8
augment:
  brightness: 0.3
  contrast: 0.3
  saturation: 0.3
  hue_deg: 15.0
