# The classical baselines and the ground-truth upper bound only (no network, no torch).
methods: [pc, ekf-rio, gt-velocity]
mode: 2d
