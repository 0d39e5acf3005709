# The direct-regression baseline (LiveHPS-style: PointNet + biGRU -> SMPL parameters), with the
# cpu model's data and budget so the comparison isolates the method:
# `sportcap train --config configs/model/direct.yaml --out DIR --data CPU_RUN/data`.
kind: direct
model:
  point_width: 256
  gru_width: 192
  head_widths: [256, 128]
data:
  window: 8
  max_points: 512
  distance_m: [5.0, 45.0]
  sensor_height_m: [1.5, 8.0]
  sensors: [os1-128-1024, os1-128-2048, os1-64-1024]
  max_occluders: 3
  max_views: 3
  train_windows: 12000
  val_windows: 800
  shards: 2
  rigs:
    - {sensors: football-4x-os1-128, venue: football}
    - {sensors: football-8x-os1-128, venue: football}
    - {sensors: basketball-2x-os1-64, venue: basketball}
  rig_train_windows: 4000
  rig_val_windows: 600
train:
  seed: 0
  batch: 16
  lr: 0.001
  steps: 5000
  val_every: 500
  threads: 1
