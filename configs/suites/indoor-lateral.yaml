# The radar looks 80–100° off the direction of travel (body moves sideways): the hard case for Doppler-only
# velocity with a narrow elevation beam.
description: indoor, radar 80–100° off travel, static scenes
radar_preset: iq1m-indoor
scene_kind: indoor
trajectory_kinds: [lateral]
duration_s: 30
n_traces: {train: 16, val: 4, test: 4}
imu_preset: mti3
