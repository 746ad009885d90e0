# Every method, planar (2-D) back ends and evaluation as in the paper, shipped weights.
# `unrio config --config default` prints the full resolved tree; any key there may be set here.
methods: [all]
mode: 2d
