# The shipped model (sportcap/sparkle/assets/sparkle_cpu.pt): small enough to train on a CPU and
# to capture 22 players at several frames a second on two cores.
# `sportcap train --config configs/model/cpu.yaml --out DIR`; the runs that trained the shipped
# checkpoint from this config, with their overrides, are in docs/sparkle_training.md.
model:
  point_width: 128
  traj_width: 32
  gru_width: 128
  head_widths: [128, 64]
  seg_widths: [64]
  local_width: 64
  anchor_width: 128
  decoder_layers: 2
  heads: 4
  ff_width: 256
  solver_width: 128
  solver_layers: 1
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
  # and windows seen by whole rigs (fixed poses, the person anywhere on the field), as sessions are
  rigs:
    - {sensors: football-4x-os1-128, venue: football}
    - {sensors: football-8x-os1-128, venue: football}
    - {sensors: basketball-2x-os1-64, venue: basketball}
  rig_train_windows: 4000
  rig_val_windows: 600
  # and the rigs' close views (the person within near_m of a sensor: legs below a pole's field of
  # view, or seen by the far sensors only), which windows drawn anywhere on the field rarely give,
  # though they are 8-10 % of a session's player-frames within 30 m (docs/sparkle_training.md)
  near_m: 12.0
  near_train_windows: 2000
  near_val_windows: 300
train:
  seed: 0
  batch: 16
  lr: 0.001
  steps: 5000
  val_every: 500
  threads: 1
