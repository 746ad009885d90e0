# Point-cloud ROS bags (no raw IQ): the CFAR/RANSAC-free point-cloud baselines in 3-D with EKF-RIO's
# published handheld IMU noise (the reader's calibration YAML is passed with --calib).
methods: [pc, ekf-rio]
mode: 3d
backends:
  imu_preset: rio-handheld
