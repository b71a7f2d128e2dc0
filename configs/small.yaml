# The run that trained the shipped default model (python/bevloc/data/default-small.pt):
#   bevloc synth data/standard --preset standard --seed 0
#   bevloc train data/standard --out runs/small --preset small --config configs/small.yaml
# Overrides of the `small` preset, sized for about an hour on 2 CPU cores.
train:
  steps: 900
  batch_size: 4
  warmup_steps: 50
  checkpoint_every: 50
  val_every: 300
  val_queries: 100
  log_every: 10
mining:
  n_offsets: 8
  n_rot: 6
