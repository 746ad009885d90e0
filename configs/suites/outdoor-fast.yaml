# 3–8 m/s rides with the outdoor waveform (v_max 1.79 m/s): Doppler aliases (v − 2k·v_max).
description: outdoor street, 3–8 m/s, Doppler aliased
radar_preset: iq1m-outdoor
scene_kind: outdoor
trajectory_kinds: [fast]
duration_s: 30
dynamic_fraction: 0.2
pedestrians: [1, 2]
moving_car_fraction: 0.2
n_traces: {train: 16, val: 4, test: 4}
imu_preset: mti3
