# A stream that resembles the trace suites (forward / lateral / diagonal ground motion, no vertical or random 3-D
# motion, indoor speeds below v_max): for fitting the uncertainty (stage 3) of models that were trained on the suites.
presets: {iq1m-indoor: 0.6, iq1m-outdoor: 0.4}
held_out_layouts: [hall]
frames_per_scene: 4
max_speed_vmax: {iq1m-indoor: 1.0, iq1m-outdoor: 3.5}
motions: {static: 0.1, forward: 0.45, lateral: 0.3, diagonal: 0.15}
yaw_rate_max_rps: 0.5
pedestrian_fraction: 0.3
ood_fraction: 0.1
