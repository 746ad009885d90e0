# Stage 2 velocity WITHOUT the direction term — only to reproduce the shipped s2-velocity and s2b-velocity steps
# (see src/unrio/weights/README.md); new runs use stage2-velocity.yaml.
epochs: 20
batch: 16
lr: 3.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.05
grad_clip: 1.0
val_fraction: 0.1
