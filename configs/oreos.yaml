# Training config of the shipped `oreos` weights (faithful OREOS, IROS 2019), sized for a shared
# 2-core CPU (about 1 training step per few seconds). On a GPU raise batch_size and steps_per_epoch.
# oreos train --data WORLD... --val VAL --out RUN --config configs/oreos.yaml
arch: oreos
sensor: hdl64
arch_options:
  channels: [8, 32, 64]
  pools: [[2, 4], [2, 5], [2, 3]]
  fc_hidden: 256
  yaw_hidden: 256
  circular: true
loss: triplet
margin: 0.5
yaw_weight: 1.0           # L = L_pr + L_theta (paper)
positive_radius_m: 1.5    # similar: GT poses within 1.5 m
hard_negative_ring_m: [2.0, 5.0]   # stage 2: hard negatives from the 2-5 m ring
stage2_start_epoch: 5     # 0-based epoch at which stage 2 starts
cross_session_prob: 0.5
augment_yaw: true
batch_size: 8
lr: 0.001                 # Adam, as in the paper
seed: 0
epochs: 10
steps_per_epoch: 100
checkpoint_every_steps: 20
threads: 1
device: cpu
val_radius_m: 1.5
val_query_spacing_m: 3.0
val_max_queries: 150
