# RPE(10 m) of pc vs unrio-velocity (spectrally refined: the methods table's default read-out) vs its raw
# network read-out, on held-out test traces (benchmarks/RESULTS_refine.md)
methods:
  - pc
  - unrio-velocity
  - name: unrio-velocity@raw
    base: unrio-velocity
    readout: default
    description: network velocity head + per-frame Σ, raw (no spectral refinement) → pose graph
