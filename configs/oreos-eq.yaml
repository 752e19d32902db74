# oreos-eq: yaw-equivariant orientation descriptor w (8 channels x 900 columns, stored float16)
# and yaw-invariant place descriptor v (128 floats, GeM over azimuth). See docs/oreos-eq.md.
# Train: nice -n 10 .venv/bin/oreos train --config configs/oreos-eq.yaml --data ... --val ... --out RUN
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
positive_radius_m: 1.5
hard_negative_ring_m: [2.0, 5.0]
stage2_start_epoch: 3
cross_session_prob: 0.5
augment_yaw: true
batch_size: 8
lr: 0.001
seed: 0
epochs: 10
steps_per_epoch: 200
checkpoint_every_steps: 50
threads: 1
device: cpu
val_radius_m: 1.5
val_query_spacing_m: 3.0
val_max_queries: 300
