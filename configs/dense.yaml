# The shipped dense-mode model (python/bevloc/models/default-dense.safetensors):
#   bevloc synth data/standard --preset standard --seed 0 --test-frames 30
#   bevloc synth data/real --preset real --test-frames 450
#   bevloc train-dense data/real data/standard --out default-dense.safetensors --config configs/dense.yaml
# Trains on the train splits only (82 real training places, 15 synthetic trajectories), keeps the
# checkpoint of the best validation NLL over both folders' val splits; the development places are
# never read. 2 CPU cores. Measurements: README "Dense mode".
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
