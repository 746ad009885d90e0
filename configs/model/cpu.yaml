# CPU preset: trains on 2 shared cores in minutes and runs well inside the 50 ms frame period.
# Input-size choices (all config; see unrio.model.config.ModelConfig):
#   angle_padding (E, A) = (2, 8): angle FFTs NOT zero-padded — the 2 × 8 AWR1843 virtual array as is
#     (padding only interpolates; the learned projection can do that on CPU-affordable inputs).
#   range_crop = 128 bins: 5.6 m indoor (Δr 4.37 cm), 11.2 m outdoor (8.74 cm), 16 m ColoRadar (all 128).
#   patch (Doppler, range) = (8, 16): IQ1M 64 × 128 → 8 × 8 = 64 tokens (+ readout); ColoRadar 128 × 128 → 16 × 8.
#   output_grid (O_E, O_A) = (8, 32): the simulator's label grid; output_patch (1, 4) → 64 queries per decoder.
name: cpu
encoding: log_phase
angle_padding: [2, 8]
range_crop: 128
patch: [8, 16]
d_model: 128
n_heads: 4
ffn_mult: 4
encoder_layers: 2
decoder_layers: 2
output_grid: [8, 32]
output_patch: [1, 4]
head_hidden: 128
dropout: 0.0
uncertainty: true
doppler_uncertainty: true
