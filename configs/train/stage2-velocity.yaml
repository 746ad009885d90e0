# Stage 2 — velocity branch: L1 on radar-frame velocity (m/s); tokenizer, encoder, velocity head train.
epochs: 20
batch: 16
lr: 3.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.05
grad_clip: 1.0
val_fraction: 0.1
direction_weight: 1.0  # 1 − cos(n̂, v*): without it the speed·direction head never learned lateral motion
