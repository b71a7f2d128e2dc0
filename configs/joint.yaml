# The shipped model fine-tuned on synthetic and real-orthophoto worlds together. Measured and NOT
# shipped: real development places 7.43 m pooled (odometry 5.65, configs/real.yaml 5.41), synthetic
# development world 7.40 m (shipped model 1.06); README "Training" and "Modes on real imagery".
#   bevloc synth data/standard --preset standard --seed 0 --test-frames 30
#   bevloc synth data/real --preset real --test-frames 450
#   bevloc train data/standard data/real --out runs/joint --preset small --config configs/joint.yaml
#   bevloc export runs/joint --out joint.safetensors --data data/standard data/real
# configs/real.yaml trained on the real worlds alone and forgot the synthetic ones; here the
# standard world's 15 training trajectories and the 82 real training places share every epoch
# equally (train.balance_dirs). Validation: each folder's validation split on its own (the standard
# world's 2 trajectories, the 11 real validation places); the development places and the
# synthetic development world are never read.
train:
  init_from: python/bevloc/models/default-small.safetensors
  steps: 600
  batch_size: 4
  warmup_steps: 50
  checkpoint_every: 50
  val_every: 200
  val_queries: 100
  log_every: 10
  balance_dirs: true
mining:
  n_offsets: 8
  n_rot: 6
augment:
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  hue_deg: 8.0
