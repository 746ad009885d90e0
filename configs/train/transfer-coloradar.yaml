# Transfer onto the coloradar preset (128 Doppler × 128 range, 10 Hz): same architecture, --init from the
# IQ1M stage-2 model; the 16 × 8 patch grid gets its own sinusoidal encoding, outputs are normalised by
# ColoRadar's r_max (128 bins) and v_max. Smaller LR, short schedule (small split).
epochs: 10
batch: 16
lr: 2.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.1
grad_clip: 1.0
depth_weight: 1.0
val_fraction: 0.1
