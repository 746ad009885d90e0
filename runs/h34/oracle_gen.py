"""Oracle (diagnostic, not a method): val traces regenerated with every physics draw kept except the fixed
per-(tx, rx) channel phase errors, set to 0 — a perfectly calibrated array. Same seeds, so the scene, trajectory, IMU
and noise draws are the same traces' (checked: every file but radar/iq and _sim/sim.json, complete.json is
byte-identical). `runs/h34/oracle_gen.py SEED OUT SUITE [N]`."""
import sys
from pathlib import Path

import unrio.sim.suites as su

orig = su.trace_physics


def no_phase(*a, **k):
    ph = orig(*a, **k)
    return ph.model_copy(update={"channel_phase_error_deg": 0.0})


su.trace_physics = no_phase
seed, out = int(sys.argv[1]), Path(sys.argv[2])
suite = sys.argv[3] if len(sys.argv) > 3 else "indoor-lateral"
n = int(sys.argv[4]) if len(sys.argv) > 4 else 4
for i in range(n):
    p = su.simulate_trace(out, suite, split="val", index=i, seed=seed)
    print(p, flush=True)
