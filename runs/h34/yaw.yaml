# H34b A/B arm: the default run config with the array yaw as a pose-graph variable
methods: [all]
mode: auto
backends:
  pgo:
    estimate_radar_yaw: true
