# Training stream as configs/train/stream.yaml, seed 12: fresh train-split scenes (2026-12-22, sixteenth session, the H35 file continued;
# seeds 7-11 were seen). `unrio train --stream
# configs/train/stream-s12.yaml`.
seed: 12
presets: {iq1m-indoor: 0.6, iq1m-outdoor: 0.4}
held_out_layouts: [hall]
frames_per_scene: 4
max_speed_vmax: {iq1m-indoor: 1.5, iq1m-outdoor: 3.5}
motions: {static: 0.08, forward: 0.3, lateral: 0.2, diagonal: 0.2, vertical: 0.07, random: 0.15}
yaw_rate_max_rps: 1.0
pedestrian_fraction: 0.3
# out-of-distribution negatives (all-zero / white-noise / random-int16 I/Q): stage 3 learns a large σ on them
ood_fraction: 0.08
randomise_physics: true
