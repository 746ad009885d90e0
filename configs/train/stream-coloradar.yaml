# Training stream for the ColoRadar preset (128 Doppler bins: its own model input shape, so its own stream).
presets: {coloradar: 1.0}
held_out_layouts: [hall]
frames_per_scene: 4
max_speed_vmax: {coloradar: 3.5}
ood_fraction: 0.08
