# oreos-eq-robust, third stage (issue 12): the shipped second stage's weights with the range image's vertical gaps
# filled before the trunk (fill_gaps: 2, oreos.models.gaps: missing rings, dropped returns), fine-tuned so the
# network learns the filled images; otherwise the second stage's recipe. See docs/training.md, "Filling the gaps".
# Train: .venv/bin/oreos train --config configs/oreos-eq-robust-c.yaml --init src/oreos/weights/oreos-eq.safetensors \
#        --data data/train/train/world_160 --data data/train/train/world_161 --val data/train/val/world_220 \
#        --out runs/eq-robust-c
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
lr_milestones: [3]
lr_gamma: 0.3
seed: 17
epochs: 4
steps_per_epoch: 150
checkpoint_every_steps: 50
threads: 1
device: cpu
val_radius_m: 3.0
val_query_spacing_m: 3.0
val_max_queries: 200
