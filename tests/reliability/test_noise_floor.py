"""Issue 15, the input-sanity gate's noise-floor check (``unrio.velocity.sanity``): the thermal noise floor of a
frame must sit within ``noise_band_db`` of the level the radar config implies. Simulated and recorded frames
pass; a frame scaled by ±40 dB, a constant frame and a receiver without noise are counted rejections whose
reason names the frame and the measured vs expected level."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from unrio.datasets.registry import open_trace
from unrio.eval.runs import run_and_evaluate
from unrio.runner.config import RunConfig
from unrio.velocity.sanity import EXPECTED_NOISE_DBFS, SanityConfig, iq_sanity, noise_floor_dbfs

REALDATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata"


def signed(u: np.ndarray) -> np.ndarray:
    return np.where(u > 32767, u - 65536, u)


def test_noise_floor_of_white_noise_is_its_level():
    rng = np.random.default_rng(0)
    shape = (64, 3, 4, 256)
    x = (rng.normal(0, 22, shape) + 1j * rng.normal(0, 22, shape)).astype(np.complex64)
    assert noise_floor_dbfs(x) == pytest.approx(20 * np.log10(22 / 32768), abs=0.3)


def test_simulated_frames_pass_and_scaled_or_dead_frames_are_rejected(tiny_path):
    tr = open_trace(tiny_path)
    for i in (0, tr.n_frames // 2, tr.n_frames - 1):  # static start, moving, end
        x = tr.iq(i)
        reason, stats = iq_sanity(x)
        assert reason is None, (i, stats)
        assert abs(stats["noise_floor_dbfs"] - EXPECTED_NOISE_DBFS) < 6.0
        assert iq_sanity(x * 100)[0] == "noise_floor_high"  # +40 dB: saturated front end / interference
        low, st = iq_sanity(x / 100)  # −40 dB: a receiver that lost its gain
        assert low == "noise_floor_low" and st["noise_floor_dbfs"] < EXPECTED_NOISE_DBFS - 35
    x = tr.iq(tr.n_frames // 2)
    assert iq_sanity(np.full_like(x, 1000 + 1000j))[0] is not None  # a constant frame
    # a dead receiver that still shows the coupling tone: no noise at all → −inf floor
    tone = 3000 * np.exp(2j * np.pi * 0.05 * np.arange(x.shape[-1]))
    fade = np.linspace(0.5, 1.0, x[..., 0].size).reshape(x.shape[:-1])[..., None]  # no rail: not 'clipped'
    assert iq_sanity((fade * tone).astype(np.complex64))[0] == "noise_floor_low"
    assert iq_sanity(x * 100, SanityConfig(expected_noise_dbfs=None))[0] is None  # the check can be off


def test_recorded_ti_frames_pass():
    """The real IWR1443 frames (OpenRadar) and the real AWR1243 DCA1000 capture sit inside the band."""
    f = REALDATA / "OpenRadar" / "doppler_example_1.npy"
    if not f.is_file():
        pytest.skip(f"OpenRadar real-data frame not present at {f}")
    raw = np.load(f)
    iq = (signed(raw.real) + 1j * signed(raw.imag)).astype(np.complex64).reshape(128, 2, 4, 128)
    reason, stats = iq_sanity(iq)
    assert reason is None, stats
    assert -80 < stats["noise_floor_dbfs"] < -70  # measured −77.3 dBFS: 14 dB below the simulator's level
    cap = REALDATA / "Radar-Musical-Instrument"
    if (cap / "realTimeData.bin").is_file():
        from unrio.datasets.dca1000 import Dca1000Trace

        tr = Dca1000Trace(cap)
        nf = [noise_floor_dbfs(tr.iq(i)) for i in range(0, tr.n_frames, 12)]
        cfg = SanityConfig()
        assert all(abs(v - cfg.expected_noise_dbfs) < cfg.noise_band_db for v in nf), nf


def test_scaled_trace_is_a_counted_rejection_naming_frame_and_levels(tiny_path, tmp_path):
    tr = open_trace(tiny_path)
    orig = tr.iq
    tr.iq = lambda i: orig(i) * (100 if i % 2 else 1)  # every odd frame 40 dB too loud
    cfg = RunConfig.model_validate({"methods": ["pc"], "mode": "2d"})
    ev = run_and_evaluate(tr, cfg, tmp_path, progress=False)
    log = ev.run.methods["pc"].measurements
    bad = [r for r in log.reason if r.startswith("input:noise_floor_high")]
    n_odd = sum(1 for i in range(len(log.t_s)) if i % 2)
    assert len(bad) >= n_odd - 1 and bad
    assert "frame " in bad[0] and "dBFS, expected -63.5 ± 25 dB" in bad[0]
    import json

    met = json.loads(next(tmp_path.glob("*/pc/*/metrics.json")).read_text())
    assert met["rejections"]["input:noise_floor_high"] == len(bad)  # one key, not one per frame
