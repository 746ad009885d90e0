# Tests only: a few thousand parameters, runs in milliseconds.
name: tiny
encoding: log_phase
angle_padding: [2, 8]
range_crop: 32
patch: [8, 16]
d_model: 16
n_heads: 2
ffn_mult: 2
encoder_layers: 1
decoder_layers: 1
output_grid: [8, 32]
output_patch: [2, 8]
head_hidden: 16
dropout: 0.0
uncertainty: true
doppler_uncertainty: true
