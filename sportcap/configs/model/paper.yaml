# The paper's widths (appendix A: PointNet 1024, GRU 512 x 2, heads 512-256, segmentation
# 1024-512-256, anchor features 1024 with a 2-layer 8-head decoder; sequence length 32, batch 32,
# learning rate 1e-3): 82.3 M parameters, as the paper's "82.3 million". For a GPU:
# `sportcap train --config configs/model/paper.yaml --out DIR` (simulating its cache takes hours on a CPU).
model:
  point_width: 1024
  traj_width: 128
  gru_width: 512
  head_widths: [512, 256]
  seg_widths: [1024, 512, 256]
  local_width: 1024
  anchor_width: 1024
  decoder_layers: 2
  heads: 8
  ff_width: 3456
  solver_width: 1024
  solver_layers: 2
data:
  window: 32
  max_points: 512
  distance_m: [5.0, 60.0]
  sensor_height_m: [1.5, 8.0]
  sensors: [os1-128-1024, os1-128-2048, os1-64-1024, vlp-16, livox-avia-like]
  max_occluders: 3
  max_views: 3
  train_windows: 60000
  val_windows: 2000
  shards: 16
train:
  seed: 0
  batch: 32
  lr: 0.001
  steps: 100000
  val_every: 2000
  checkpoint_every: 1000
  threads: 8
