# Stage 3 — Doppler branch: NLL of the uncertainty decoder only: metric depth (paper) + per-pixel Doppler
# residual vs the simulator's true radial velocity (dedicated Doppler log-variance, weight 1).
epochs: 6
batch: 32
lr: 1.0e-3
weight_decay: 0.0
warmup_frac: 0.05
grad_clip: 1.0
doppler_nll_weight: 1.0
val_fraction: 0.1
