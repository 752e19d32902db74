# Fine-tuning config of the shipped `oreos` weights: the second of two runs (see docs/training.md).
# The first run is configs/oreos.yaml (52 epochs); this one starts from its weights:
# oreos train --data WORLD... --val VAL --out RUN2 --config configs/oreos-finetune.yaml --init RUN1/model.safetensors
# It differs from configs/oreos.yaml in: stage 2 from the start, lr 0.0003 (x0.3 at epochs 15 and 23), 30 epochs,
# seed 2, and yaw_weight 2.5 (the paper's joint loss has 1; see docs/training.md for why).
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
yaw_weight: 2.5           # L = L_pr + 2.5 L_theta
positive_radius_m: 1.5    # similar: GT poses within 1.5 m
same_world_negative_prob: 0.75     # stage 1: random negatives mostly from the anchor's own town
hard_negative_ring_m: [2.0, 5.0]   # stage 2: hard negatives from the 2-5 m ring
stage2_start_epoch: 0     # the first run ended in stage 2
hard_negative_fraction: 0.25       # stage 2: a quarter of each batch hard (all of it collapsed v here)
cross_session_prob: 0.5
augment_yaw: true
batch_size: 8
lr: 0.0003                # Adam
lr_milestones: [14, 22]
lr_gamma: 0.3
seed: 2
epochs: 30
steps_per_epoch: 400
checkpoint_every_steps: 100
threads: 1
device: cpu
val_radius_m: 1.5
val_query_spacing_m: 3.0
val_max_queries: 150
