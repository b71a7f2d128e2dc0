# The shipped model fine-tuned on real-orthophoto worlds (the synthetic-trained weights start the run).
# Not shipped: better than the shipped model on the real development places, but it forgets the
# synthetic worlds (README "Modes on real imagery" and "Training" have the numbers).
#   bevloc synth data/real --preset real --test-frames 450
#   bevloc train data/real --out runs/real --preset small --config configs/real.yaml
#   bevloc export runs/real --out real_ft.safetensors --data data/real
# Trains on the train places only; validation (and the export's temperature calibration) on the
# val places; the dev places are never read. Photometric jitter stands in for the camera/map
# colour gap of real bags. Measured: 2727 s for the 600 steps on the 2 CPU cores, shared with
# evaluation runs part of the time.
train:
  init_from: python/bevloc/models/default-small.safetensors
  steps: 600
  batch_size: 4
  warmup_steps: 50
  checkpoint_every: 50
  val_every: 200
  val_queries: 100
  log_every: 10
mining:
  n_offsets: 8
  n_rot: 6
augment:
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  hue_deg: 8.0
