# Stage 2 velocity WITHOUT the direction term — only to reproduce the shipped s2b-velocity step (see weights README).
epochs: 20
batch: 16
lr: 3.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.05
grad_clip: 1.0
val_fraction: 0.1
