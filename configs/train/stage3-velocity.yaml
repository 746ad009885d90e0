# Stage 3 — velocity branch: Gaussian NLL of the per-axis log-variance head only (estimate detached).
epochs: 6
batch: 32
lr: 1.0e-3
weight_decay: 0.0
warmup_frac: 0.05
grad_clip: 1.0
val_fraction: 0.1
augment: {azimuth_flip: 0.5, doppler_flip: 0.5, amplitude_sigma: 0.2, phase_rotation: true}
