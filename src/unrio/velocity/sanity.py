"""Input-sanity gate of the IQ front ends: frames no radar can have recorded become counted rejections.

A CFAR front end on garbage finds no targets and the method silently falls back to the IMU; a network front
end on garbage returns a confident velocity (a constant 3.42 m/s on all-zero input). :func:`iq_sanity` checks a
frame ``(chirp, tx, rx, sample)`` before any front end sees it:

* ``non_finite`` — NaN or inf samples;
* ``all_zero`` — no energy at all (a dead channel, zero-filled packets);
* ``clipped`` — more than ``max_clipped_fraction`` of the I and Q components sit at the frame's rail (the
  int16 extremes, or any level the ADC or a converter clipped at): natural data reach their maximum once;
* ``no_structure`` — the range profile (power over fast-time frequency, averaged over ``PROFILE_ROWS``
  chirp × antenna rows spread over the frame)
  is flat to within ``min_structure_db`` (peak over median). A receiving FMCW radar always sees its own
  antenna coupling and near-range returns far above the noise floor (≥ 25 dB on simulated and recorded
  frames); white noise, random I/Q or a noise-only channel averages to a flat profile (< 1 dB);
* ``noise_floor_low`` / ``noise_floor_high`` — the thermal noise floor (:func:`noise_floor_dbfs`) more than
  ``noise_band_db`` below / above ``expected_noise_dbfs``: a dead or disconnected receiver, a frame scaled
  to almost nothing, a stuck or constant converter (low); a saturated front end, interference or a wrong
  scale factor in a reader (high). The reason names the frame and the measured and expected levels in dB.

The expected level is what the radar config implies. Every reader decodes to int16 ADC counts (the DCA1000
and ColoRadar layouts, the simulator's writer), so levels are in dBFS per I/Q component re the converter's
full scale 2¹⁵ counts; the TI receiver chain at its default RX gain places the thermal noise at
``EXPECTED_NOISE_DBFS`` = −63.5 dBFS (22 counts per I/Q: the simulator's calibrated ``noise_std_counts``,
``benchmarks/RESULTS_realism.md``), independent of the chirp settings (the floor is per sample). Measured
with :func:`noise_floor_dbfs`: simulated traces −59 … −66 dBFS (the per-trace noise draw, static or moving),
the real IWR1443 frames of ``shared/realdata/OpenRadar`` −77 and −71 dBFS, the real AWR1243 DCA1000 capture
(``Radar-Musical-Instrument``) −57 dBFS. ``noise_band_db`` = 25 dB covers those and TI's RX-gain range
(24–48 dB); a frame scaled by ±40 dB is outside it.

:class:`SanityGate` wraps a front end: a failing frame is ``Rejection(t_s, 'input:<reason>')`` and the wrapped
front end never runs on it. The check runs once per frame (``Frame.memo``) however many front ends share it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.fft as sfft
from scipy.stats import gamma

from unrio.velocity.measurement import Frame, FrontEnd, Measurement, Rejection

#: chirp × antenna rows averaged into the range profile (spread over the frame)
PROFILE_ROWS = 64

#: reasons the gate gives, in the order they are tested
REASONS = ("non_finite", "all_zero", "clipped", "no_structure", "noise_floor_low", "noise_floor_high")

#: int16 ADC full scale (counts): the unit every reader decodes I/Q into
ADC_FULL_SCALE_COUNTS = 32768.0
#: thermal noise per I/Q component implied by the radar config (dBFS re ADC_FULL_SCALE_COUNTS; module doc)
EXPECTED_NOISE_DBFS = -63.5
#: quantile of the range–Doppler power cells taken as the noise floor (module doc of :func:`noise_floor_dbfs`)
NOISE_QUANTILE = 0.2


@dataclass(frozen=True)
class SanityConfig:
    """Thresholds of the gate: ``max_clipped_fraction`` of I/Q components at the rail, ``min_structure_db``
    range-profile peak over median (dB), the noise floor within ``noise_band_db`` of ``expected_noise_dbfs``
    (dBFS per I/Q component; None: not checked)."""

    max_clipped_fraction: float = 0.01
    min_structure_db: float = 6.0
    expected_noise_dbfs: float | None = EXPECTED_NOISE_DBFS
    noise_band_db: float = 25.0


@lru_cache(maxsize=16)
def _gamma_quantile_of_mean(q: float, k: int) -> float:
    """``q``-quantile of the mean of ``k`` unit-mean exponential variables (Gamma(k, 1/k))."""
    return float(gamma.ppf(q, k) / k)


def noise_floor_dbfs(iq: np.ndarray, quantile: float = NOISE_QUANTILE) -> float:
    """Thermal noise floor of one frame ``(chirp, tx, rx, sample)``: dBFS per I/Q component (−inf: none).

    The range–Doppler map of the first TX (Hann on both axes, power averaged over the RX channels) holds the
    returns on a few ridges and white noise everywhere else, static or moving radar alike; the ``quantile``
    of its cells, divided by that quantile of the noise-only distribution (the mean of ``rx`` exponentials)
    and by the window's noise gain, is the per-component noise variance. Unbiased on white noise to 0.1 dB;
    ~2 ms on a 64 × 4 × 256 TX slice (one core).
    """
    x = np.asarray(iq)
    if x.ndim != 4:
        raise ValueError(f"noise_floor_dbfs: expected (chirp, tx, rx, sample), found shape {x.shape}")
    n_c, _, n_r, n_s = x.shape
    wc = np.hanning(n_c) if n_c > 1 else np.ones(1)
    ws = np.hanning(n_s) if n_s > 1 else np.ones(1)
    y = x[:, 0].astype(np.complex64) * (wc[:, None, None] * ws[None, None, :]).astype(np.float32)
    Y = sfft.fft2(y, axes=(0, 2), workers=1)  # scipy: ~8× numpy's on these strided axes
    power = np.mean(Y.real ** 2 + Y.imag ** 2, axis=1)  # (chirp, sample)
    cell = float(np.quantile(power, quantile)) / _gamma_quantile_of_mean(quantile, n_r)
    var = cell / (2.0 * float(np.sum(wc ** 2)) * float(np.sum(ws ** 2)))  # per I/Q component
    return float(10 * np.log10(var / ADC_FULL_SCALE_COUNTS ** 2)) if var > 0 else float("-inf")


def iq_sanity(iq: np.ndarray, cfg: SanityConfig = SanityConfig()) -> tuple[str | None, dict]:
    """``(reason or None, statistics)`` of one complex frame ``(chirp, tx, rx, sample)``; statistics:
    ``energy`` (mean |x|², ADC counts²), ``clipped_fraction``, ``structure_db``, ``noise_floor_dbfs``."""
    x = np.ascontiguousarray(iq, dtype=np.complex64)
    stats: dict = {}
    energy = float(np.vdot(x.ravel(), x.ravel()).real / x.size)  # NaN/inf anywhere propagate here
    if not np.isfinite(energy):
        return "non_finite", stats
    stats["energy"] = energy
    if energy == 0.0:
        return "all_zero", stats
    parts = np.abs(x.view(np.float32))  # I and Q components, interleaved
    rail = float(parts.max())
    clipped = float(np.count_nonzero(parts >= rail * (1 - 1e-3)) / parts.size)
    stats["clipped_fraction"] = clipped
    if clipped > cfg.max_clipped_fraction:
        return "clipped", stats
    x2 = x.reshape(-1, x.shape[-1])
    x2 = x2[:: max(1, len(x2) // PROFILE_ROWS)]  # a few dozen chirps × antennas flatten white noise enough
    prof = np.mean(np.abs(np.fft.fft(x2, axis=-1)) ** 2, axis=0)
    med = float(np.median(prof))
    structure_db = float(10 * np.log10(prof.max() / med)) if med > 0 else float("inf")
    stats["structure_db"] = structure_db
    if structure_db < cfg.min_structure_db:
        return "no_structure", stats
    if cfg.expected_noise_dbfs is not None:
        nf = noise_floor_dbfs(x)
        stats["noise_floor_dbfs"] = nf
        if nf < cfg.expected_noise_dbfs - cfg.noise_band_db:
            return "noise_floor_low", stats
        if nf > cfg.expected_noise_dbfs + cfg.noise_band_db:
            return "noise_floor_high", stats
    return None, stats


def rejection_reason(reason: str, stats: dict, cfg: SanityConfig, index: int | None = None) -> str:
    """The :class:`Rejection` reason ``input:<reason>``; the noise-floor reasons add the frame and the
    measured vs expected level (``input:noise_floor_low: frame 12: noise floor -103.5 dBFS, expected
    -63.5 ± 25 dB``)."""
    if not reason.startswith("noise_floor"):
        return f"input:{reason}"
    where = "" if index is None else f" frame {index}:"
    return (f"input:{reason}:{where} noise floor {stats['noise_floor_dbfs']:.1f} dBFS, expected "
            f"{cfg.expected_noise_dbfs:.1f} ± {cfg.noise_band_db:g} dB (dead receiver or zeros below, "
            f"saturation or interference above)")


class SanityGate:
    """A front end that refuses frames :func:`iq_sanity` fails and passes the rest to ``inner``."""

    def __init__(self, inner: FrontEnd, cfg: SanityConfig = SanityConfig()):
        self.inner, self.cfg = inner, cfg
        self.name = inner.name

    def __call__(self, frame: Frame) -> Measurement:
        reason, stats = frame.memo(("iq_sanity", self.cfg), lambda: iq_sanity(frame.iq(), self.cfg))
        if reason is not None:
            return Rejection(frame.t_s, rejection_reason(reason, stats, self.cfg, frame.index), self.name)
        return self.inner(frame)

    def describe(self) -> dict:
        return {**self.inner.describe(), "input_gate": {"max_clipped_fraction": self.cfg.max_clipped_fraction,
                                                        "min_structure_db": self.cfg.min_structure_db,
                                                        "expected_noise_dbfs": self.cfg.expected_noise_dbfs,
                                                        "noise_band_db": self.cfg.noise_band_db}}
