# Moving people in every trace: returns that violate the static-world Doppler relation.
description: indoor with 1–4 walking pedestrians (body + limb micro-Doppler)
radar_preset: iq1m-indoor
scene_kind: indoor
trajectory_kinds: [forward, mixed, lateral]
duration_s: 30
dynamic_fraction: 1.0
pedestrians: [1, 4]
n_traces: {train: 16, val: 4, test: 4}
imu_preset: mti3
