# A radar at rest with walkers in view, then a ride: the case of the IMU-stillness cue (issue #12, H25b / H26c in
# benchmarks/RESULTS_refine.md; the ninth session's wait2 / wait3 were made from a suite like this one, lost with its
# machine). Walkers defeat both at-rest tests of the spectrum; the IMU says the radar is still.
description: indoor room, 4–5 walking pedestrians, 6 s at rest before the ride
radar_preset: iq1m-indoor
scene_kind: indoor
scene_layouts: [room]
trajectory_kinds: [forward, mixed, lateral]
duration_s: 30
stationary_s: 6.0
dynamic_fraction: 1.0
pedestrians: [4, 5]
n_traces: {train: 0, val: 8, test: 8}
imu_preset: mti3
