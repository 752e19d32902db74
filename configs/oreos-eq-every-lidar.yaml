# oreos-eq for every LiDAR (issue 28, stage d): the shipped stage-c weights fine-tuned on simulated worlds of
# eight LiDARs, every one seen through the model's HDL-64E projection as build-map and localize see it: the
# HDL-64E worlds 160-161 of stages a-c and 170-177 (VLP-16 twice, OS1-64, OS0-64, Livox Avia, HDL-32E,
# Livox Mid-360, OS1-128). The rings damage empties every other beam of the scan's own LiDAR; a limited field of
# view (the Avia) draws positives within half its field of its own heading. See docs/training.md, "Every LiDAR".
# Worlds: .venv/bin/python scripts/make_training_worlds.py --out data/train --only 160 161 170 171 172 173 174 175 \
#         176 177 230 231 232 233
# Train:  .venv/bin/oreos train --config configs/oreos-eq-every-lidar.yaml --init src/oreos/weights/oreos-eq.safetensors \
#         --data data/train/train/world_160 --data data/train/train/world_161 --data data/train/train/world_170 ... \
#         --data data/train/train/world_177 --val data/train/val/world_230 --val data/train/val/world_233 \
#         --out runs/eq-every-lidar --cache data/cache
arch: oreos-eq
sensor: hdl64
place_dim: 128
orient_dim: 8
arch_options:
  trunk_channels: [8, 16, 32, 32, 64]
  trunk_col_dilations: [1, 1, 1, 2, 4]
  orient_hidden: 32
  orient_kernel: 5
  place_hidden: 256
  temperature: 0.05
  label_sigma_cols: 1.0
  yaw_loss_weight: 1.0
  fill_gaps: 2
loss: triplet
margin: 0.5
yaw_weight: 1.0
aligned_weight: 1.0
aligned_margin: 0.2
damage_prob: 0.85
damage_kinds: [drop, sector, rings, rings, noise, crop, crop]
positive_radius_m: 1.5
hard_negative_ring_m: [3.5, 12.0]
stage2_start_epoch: 0
hard_negative_fraction: 0.25
same_world_negative_prob: 0.75
cross_session_prob: 0.5
augment_yaw: true
batch_size: 8
lr: 0.0001
lr_milestones: [7]
lr_gamma: 0.3
seed: 17
epochs: 10
steps_per_epoch: 150
checkpoint_every_steps: 50
threads: 1
device: cpu
val_radius_m: 3.0
val_query_spacing_m: 3.0
val_max_queries: 200
