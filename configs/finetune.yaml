# Fine-tuning of the shipped model with far offset negatives (MiningConfig.far_offsets):
#   bevloc train data/standard --out runs/finetune --preset small --config configs/finetune.yaml
#   bevloc export runs/finetune --out python/bevloc/models/default-small.pt --data data/standard
# It starts from the weights trained by configs/small.yaml (1000 steps; that model is
# `git show 98c2ee1:python/bevloc/models/default-small.pt`, the default before this fine-tune) and
# adds 8 chips per sample 4.2-9 m from the truth, all negatives, so that the fine volume falls off
# across a tracking window.
train:
  steps: 500
  batch_size: 4
  warmup_steps: 50
  checkpoint_every: 50
  val_every: 250
  val_queries: 100
  log_every: 10
  init_from: python/bevloc/models/default-small.pt
mining:
  n_offsets: 8
  n_rot: 6
  far_offsets: 8
