# RPE(10 m) of pc vs unrio-velocity (raw and refined read-out) on held-out test traces (benchmarks/RESULTS_refine.md)
methods:
  - pc
  - unrio-velocity
  - name: unrio-velocity@refined
    base: unrio-velocity
    readout: refined
    description: network velocity head refined against the spectrum (unrio.velocity.refine) → pose graph
