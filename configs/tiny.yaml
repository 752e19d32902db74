# A tiny smoke-test run (seconds): small layers, a few steps.
arch: oreos
arch_options:
  channels: [4, 8, 8]
  pools: [[2, 4], [2, 5], [2, 3]]
  fc_hidden: 32
  yaw_hidden: 16
batch_size: 4
epochs: 2
steps_per_epoch: 5
stage2_start_epoch: 1
checkpoint_every_steps: 5
