# The direct-regression baseline (LiveHPS-style: PointNet + biGRU -> SMPL parameters), on the cpu
# model's data and training budget (its sections) so the comparison isolates the method:
# `sportcap train --config configs/model/direct.yaml --out DIR --data CPU_RUN/data`.
base: cpu.yaml
kind: direct
model:
  point_width: 256
  gru_width: 192
  head_widths: [256, 128]
