# Training stream for the IQ1M family (2026-12-21, H18): configs/train/stream.yaml with more and more walkers
# (pedestrian_fraction 0.3 → 0.5, 1–3 → 1–4 people, as in the indoor-dynamic suite) and outdoor speeds up to 4.5 × v_max
# (3.5 before; the outdoor-fast suite rides at 3–8 m/s = up to 4.5 × v_max of the outdoor waveform), where the
# selection by the shipped read-out says the continued models lose (walkers) or never trained (the fastest rides).
presets: {iq1m-indoor: 0.6, iq1m-outdoor: 0.4}
held_out_layouts: [hall]
frames_per_scene: 4
max_speed_vmax: {iq1m-indoor: 1.5, iq1m-outdoor: 4.5}
motions: {static: 0.08, forward: 0.3, lateral: 0.2, diagonal: 0.2, vertical: 0.07, random: 0.15}
yaw_rate_max_rps: 1.0
pedestrian_fraction: 0.5
pedestrians: [1, 4]
ood_fraction: 0.08
randomise_physics: true
