# GRT baseline — velocity only with GRT's encoding and loss sqrt(‖v̂ − v*‖² + 1); no uncertainty modules.
epochs: 20
batch: 16
lr: 3.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.05
grad_clip: 1.0
grt_loss: grt
val_fraction: 0.1
direction_weight: 1.0  # 1 − cos(n̂, v*): without it the speed·direction head never learned lateral motion
