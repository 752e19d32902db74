# LocNet (base), Yin et al.: ring range histograms + small CNN, Siamese, contrastive loss, no hard negatives.
# oreos train --data WORLD... --val VAL --out RUN --config configs/locnet.yaml
# Budget-sized for this 2-core machine (about 10 minutes); see docs/training.md, "LocNet and LocNet++".
arch: locnet
sensor: hdl64
arch_options: {bins: 80, width: 32, hidden: 256}
loss: contrastive          # pairs: (anchor, similar) label 1, (anchor, dissimilar) label 0
margin: 1.0
yaw_weight: 0.0            # LocNet has no yaw
positive_radius_m: 1.5
hard_negative_ring_m: [2.0, 5.0]
stage2_start_epoch: 1000   # never: random negatives only (stage 1), as the original
cross_session_prob: 0.5
augment_yaw: true          # histograms are yaw-invariant; harmless
batch_size: 16
lr: 0.001
seed: 0
epochs: 20
steps_per_epoch: 50
checkpoint_every_steps: 25
threads: 1
device: cpu
val_radius_m: 1.5
val_query_spacing_m: 3.0
val_max_queries: 150
