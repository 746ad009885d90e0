# Paper-scale preset (GPU): angle FFTs padded to 64 × 64, full 256 range bins, GRT "small" width, 4 + 4 layers.
#   patch (Doppler, range) = (2, 4) → IQ1M 32 × 64 = 2048 tokens (as GRT); token = 64·64·3·2·4 = 98304 values.
#   output_grid (8, 32) as the simulator's labels; output_patch (1, 1) → 256 queries.
name: paper
encoding: log_phase
angle_padding: [64, 64]
range_crop: 256
patch: [2, 4]
d_model: 512
n_heads: 8
ffn_mult: 4
encoder_layers: 4
decoder_layers: 4
output_grid: [8, 32]
output_patch: [1, 1]
head_hidden: 512
dropout: 0.1
uncertainty: true
doppler_uncertainty: true
