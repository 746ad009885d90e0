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
  frames); white noise, random I/Q or a noise-only channel averages to a flat profile (< 1 dB).

:class:`SanityGate` wraps a front end: a failing frame is ``Rejection(t_s, 'input:<reason>')`` and the wrapped
front end never runs on it. The check runs once per frame (``Frame.memo``) however many front ends share it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unrio.velocity.measurement import Frame, FrontEnd, Measurement, Rejection

#: chirp × antenna rows averaged into the range profile (spread over the frame)
PROFILE_ROWS = 64

#: reasons the gate gives, in the order they are tested
REASONS = ("non_finite", "all_zero", "clipped", "no_structure")


@dataclass(frozen=True)
class SanityConfig:
    """Thresholds of the gate: ``max_clipped_fraction`` of I/Q components at the rail, ``min_structure_db``
    range-profile peak over median (dB)."""

    max_clipped_fraction: float = 0.01
    min_structure_db: float = 6.0


def iq_sanity(iq: np.ndarray, cfg: SanityConfig = SanityConfig()) -> tuple[str | None, dict]:
    """``(reason or None, statistics)`` of one complex frame ``(chirp, tx, rx, sample)``; statistics:
    ``energy`` (mean |x|², ADC counts²), ``clipped_fraction``, ``structure_db``."""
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
    return None, stats


class SanityGate:
    """A front end that refuses frames :func:`iq_sanity` fails and passes the rest to ``inner``."""

    def __init__(self, inner: FrontEnd, cfg: SanityConfig = SanityConfig()):
        self.inner, self.cfg = inner, cfg
        self.name = inner.name

    def __call__(self, frame: Frame) -> Measurement:
        reason, _ = frame.memo(("iq_sanity", self.cfg), lambda: iq_sanity(frame.iq(), self.cfg))
        if reason is not None:
            return Rejection(frame.t_s, f"input:{reason}", self.name)
        return self.inner(frame)

    def describe(self) -> dict:
        return {**self.inner.describe(), "input_gate": {"max_clipped_fraction": self.cfg.max_clipped_fraction,
                                                        "min_structure_db": self.cfg.min_structure_db}}
