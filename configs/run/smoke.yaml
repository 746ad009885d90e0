# Plumbing check in seconds: every method on the first 60 frames with randomly initialised tiny networks.
methods: [all]
mode: 2d
frontends:
  network:
    weights: random
    random_model: tiny
    num_threads: 1
runner:
  max_frames: 60
