# ColoRadar-like handheld rig (3-D sway, vertical bob) indoors; coloradar waveform stand-in (128 × 3 × 4 × 128).
description: coloradar preset, handheld walking indoors, MicroStrain GX5-class IMU
radar_preset: coloradar
scene_kind: indoor
trajectory_kinds: [handheld]
planar: false
duration_s: 40
dynamic_fraction: 0.2
pedestrians: [1, 2]
p_body_radar: [0.05, 0.02, 0.08]
rpy_body_radar_deg: [0.5, -1.0, 1.5]  # small mount misalignment (radar vs IMU)
imu_preset: gx5
n_traces: {train: 12, val: 3, test: 3}
