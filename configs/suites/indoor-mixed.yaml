# Turns, forward and lateral segments; mildly 3-D (height and tilt changes).
description: indoor, turns with forward and lateral segments, some people
radar_preset: iq1m-indoor
scene_kind: indoor
trajectory_kinds: [mixed, forward, lateral]
planar: false
duration_s: 40
dynamic_fraction: 0.25
pedestrians: [1, 2]
n_traces: {train: 16, val: 4, test: 4}
imu_preset: mti3
