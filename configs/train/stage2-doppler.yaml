# Stage 2 — Doppler branch: L1 on the normalised Doppler image vs d* = −v*·u (+ the depth term, weight 1,
# so the depth channel whose log-variance weights the WLS does not drift); tokenizer, encoder, decoder train.
epochs: 20
batch: 16
lr: 3.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.05
grad_clip: 1.0
depth_weight: 1.0
val_fraction: 0.1
