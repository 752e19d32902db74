# Training config of the shipped `oreos` weights (faithful OREOS, IROS 2019), sized for a 2-core
# CPU (about 0.3 s per step of 8 triplets with one thread). On a GPU raise batch_size and steps_per_epoch.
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
same_world_negative_prob: 0.75     # stage 1: random negatives mostly from the anchor's own town
hard_negative_ring_m: [2.0, 5.0]   # stage 2: hard negatives from the 2-5 m ring
stage2_start_epoch: 20    # 0-based epoch at which stage 2 starts
hard_negative_fraction: 0.25       # stage 2: a quarter of each batch hard (all of it collapsed v here)
cross_session_prob: 0.5
augment_yaw: true
batch_size: 8
lr: 0.001                 # Adam, as in the paper
lr_milestones: [30, 36]   # then x0.3, x0.09 to settle
lr_gamma: 0.3
seed: 1
epochs: 40
steps_per_epoch: 400
checkpoint_every_steps: 100
threads: 1
device: cpu
val_radius_m: 1.5
val_query_spacing_m: 3.0
val_max_queries: 150
