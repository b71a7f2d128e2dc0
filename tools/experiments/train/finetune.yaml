# An experiment, not the shipped model: fine-tuning the shipped model with far offset negatives
# (MiningConfig.far_offsets, TrainConfig.init_from):
#   bevloc train data/standard --out runs/finetune --preset small --config tools/experiments/train/finetune.yaml
#   bevloc export runs/finetune --out runs/finetune.safetensors --data data/standard
# It starts from the shipped weights (configs/small.yaml, 1000 steps) and adds 8 chips per sample
# 4.2-9 m from the truth, all negatives, so that the fine volume falls off across a tracking window.
# Measured (2026-12-13): validation recall@1/5/10 0.13/0.56/0.76 (shipped 0.04/0.45/0.63), but on
# the development set (tools/synth_dev.py, tools/dev_localize.py; yaw estimate +-20 deg every 5
# with the yaw factor, the settings of that day)
# GPS-first APE pooled 18.4 m against the shipped model's 21.5 m, neither beating odometry's 16.3 m
# (dev_00 lost to "ambiguous" rejections, under the stricter mode test of that day); kept as a
# recipe, not shipped.
train:
  steps: 500
  batch_size: 4
  warmup_steps: 50
  checkpoint_every: 50
  val_every: 250
  val_queries: 100
  log_every: 10
  init_from: python/bevloc/models/default-small.safetensors
mining:
  n_offsets: 8
  n_rot: 6
  far_offsets: 8
