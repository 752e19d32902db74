# oreos-eq fine-tuned for retrieval under damage (issue 12): the shipped oreos-eq architecture, started from its
# weights (--init), trained with image-space damage of the anchors (oreos.training.augment) and an aligned place
# loss on w (the similarity oreos.localization.retrieval re-ranks by). See docs/training.md, "oreos-eq: robust retrieval".
# Train: .venv/bin/oreos train --config configs/oreos-eq-robust.yaml --init src/oreos/weights/oreos-eq.safetensors \
#        --data data/train/train/world_160 ... --val data/train/val/world_210 --out runs/eq-robust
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
loss: triplet
margin: 0.5
yaw_weight: 1.0
aligned_weight: 1.0
aligned_margin: 0.2
damage_prob: 0.8
positive_radius_m: 1.5
hard_negative_ring_m: [3.5, 12.0]
stage2_start_epoch: 2
hard_negative_fraction: 0.25
same_world_negative_prob: 0.75
cross_session_prob: 0.5
augment_yaw: true
batch_size: 8
lr: 0.0003
lr_milestones: [4]
lr_gamma: 0.3
seed: 12
epochs: 6
steps_per_epoch: 150
checkpoint_every_steps: 50
threads: 1
device: cpu
val_radius_m: 3.0
val_query_spacing_m: 3.0
val_max_queries: 200
