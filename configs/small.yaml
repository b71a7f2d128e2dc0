# The run that trained the shipped default model (python/bevloc/models/default-small.safetensors, model weights only):
#   bevloc synth data/standard --preset standard --seed 0
#   bevloc train data/standard --out runs/small --preset small --config configs/small.yaml
# Overrides of the `small` preset, sized for about 45 minutes on 2 CPU cores (2-3 s per step).
train:
  steps: 1000
  batch_size: 4
  warmup_steps: 100
  checkpoint_every: 50
  val_every: 250
  val_queries: 100
  log_every: 10
mining:
  n_offsets: 8
  n_rot: 6
