# Street with facades, parked cars, poles and trees (IQ1M outdoor waveform, v_max 1.79 m/s).
description: outdoor street, walking pace, occasional pedestrians / passing car
radar_preset: iq1m-outdoor
scene_kind: outdoor
trajectory_kinds: [forward]
duration_s: 30
dynamic_fraction: 0.3
pedestrians: [1, 2]
moving_car_fraction: 0.2
p_body_radar: [0.06, 0.0, -0.11]
n_traces: {train: 16, val: 4, test: 4}
imu_preset: mti3
