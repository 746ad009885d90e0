"""experiments/ab/rlog.py: the unrio CLI with every SpectralRefiner.refine call logged (H29/H30).

``RLOG=out.json python experiments/ab/rlog.py run TRACE --mode 2d -m unrio-velocity --threads 1``: per refined frame
its time, answer and σ, reason, winning start (``prior``, ``picked``), cells, inlier share and azimuth spread, the network
prior (v0, σ0), the track given (v, σ, source) and every start's and search candidate's (support, answer after 2 IRLS
iterations) — the input of ``ambiguity.py``. ``SAVE_T`` (comma-separated frame times) and ``SAVE_DIR``: those frames'
refine inputs are saved as ``<t>.npz`` for an offline replay. The environment switches of ``run.py`` apply
(``TRACKSTART``, ``AMBIG``, ``UNDO``, ``STILL``)."""
import atexit
import json
import os
import runpy
import sys
from pathlib import Path

import numpy as np

from unrio.velocity import network, refine

LOG: list = []
_t = [0.0]
_buf: list = []
SAVE = {round(float(s), 4) for s in os.environ.get("SAVE_T", "").split(",") if s}
_meas, _ref, _sup = (network.NetworkVelocityEstimator.measurement, refine.SpectralRefiner.refine,
                     refine.SpectralRefiner._support)


def measurement(self, t_s, *a, **k):
    _t[0] = float(t_s)
    return _meas(self, t_s, *a, **k)


def support(self, found, starts):
    out = _sup(self, found, starts)
    _buf.extend((float(s), np.asarray(c).tolist()) for s, _, c in out)
    return out


def ref(self, cube, v0, cov0, dc=None, track=None, track_source="last", **k):
    _buf.clear()
    r = _ref(self, cube, v0, cov0, dc, track, track_source, **k)
    LOG.append(dict(t=_t[0], v=r.v.tolist(), s=np.sqrt(np.diag(r.cov)).tolist(), reason=r.reason, prior=r.prior,
                    picked=bool(r.picked), n=r.n_cells, frac=r.inlier_fraction, spread=r.azimuth_spread,
                    v0=np.asarray(v0).tolist(), s0=np.sqrt(np.diag(cov0)).tolist(), src=track_source,
                    tv=None if track is None else np.asarray(track[0]).tolist(),
                    ts=None if track is None else np.sqrt(np.diag(track[1])).tolist(), sup=list(_buf)))
    if round(_t[0], 4) in SAVE:
        np.savez(os.path.join(os.environ["SAVE_DIR"], f"{_t[0]:.4f}.npz"), cube=cube, v0=v0, cov0=cov0,
                 dc=dc if dc is not None else np.zeros(0), tv=track[0] if track else np.zeros(0),
                 tc=track[1] if track else np.zeros(0), src=track_source, kw=json.dumps(k))
    return r


network.NetworkVelocityEstimator.measurement = measurement
refine.SpectralRefiner.refine = ref
refine.SpectralRefiner._support = support
atexit.register(lambda: Path(os.environ["RLOG"]).write_text(json.dumps(LOG)))
sys.argv[0] = str(Path(__file__).with_name("run.py"))
runpy.run_path(sys.argv[0], run_name="__main__")   # run.py's switches, then the CLI
