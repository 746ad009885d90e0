# Longboard rides along long corridors: mostly above the coloradar v_max (≈2.5 m/s), so Doppler aliases.
description: coloradar preset, 2.4–6.4 m/s rides (mostly above v_max), GX5-class IMU
radar_preset: coloradar
scene_kind: indoor
scene_layouts: [corridor]
trajectory_kinds: [fast]
speed_scale: 0.8
planar: false
duration_s: 30
p_body_radar: [0.05, 0.02, 0.08]
rpy_body_radar_deg: [0.5, -1.0, 1.5]  # small mount misalignment (radar vs IMU)
imu_preset: gx5
clearance_m: 0.5
n_traces: {train: 12, val: 3, test: 3}
