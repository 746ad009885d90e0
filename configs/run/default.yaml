# Every method, shipped weights; mode auto: planar (2-D) back ends and evaluation as in the paper, 3-D on a
# trace marked `planar: false` or whose IMU shows non-planar motion.
# `unrio config --config default` prints the full resolved tree; any key there may be set here.
methods: [all]
mode: auto
