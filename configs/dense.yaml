# The shipped dense-mode model (python/bevloc/models/default-dense.safetensors):
#   bevloc synth data/standard --preset standard --seed 0
#   bevloc synth data/real150 --preset real --frames 150 --test-frames 450
#   bevloc train-dense data/real150 data/standard --out default-dense.safetensors --config configs/dense.yaml
# Trains on the train splits only (82 real training places with 15 s drives, 6142 windows; the
# standard world's 15 training trajectories, 1485 windows), keeps the checkpoint of the best
# validation NLL over both folders' val splits; the development places are never read. 238 s on
# the 2 CPU cores (shared with localization runs). `--frames 150` is what changed from the
# previous model (3 s training drives, 1162 real windows): README "Dense mode".
steps: 600
batch: 8
lr: 0.0015
search_cells: 14
yaws: 9
yaw_step_deg: 2.5
jitter: true
val_every: 200
net:
  dim: 16
  width: 32
