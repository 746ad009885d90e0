# Walking / cart motion along the radar boresight in rooms, corridors and halls (IQ1M indoor waveform).
description: indoor, radar looks along travel, 0.3–1.8 m/s (≈ 1/3 of the frames above the 1.22 m/s v_max), static scenes
radar_preset: iq1m-indoor
scene_kind: indoor
trajectory_kinds: [forward]
duration_s: 30
n_traces: {train: 16, val: 4, test: 4}
imu_preset: mti3
