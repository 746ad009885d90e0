"""Augmentations reproduce the spectrum of the physically mirrored / time-reversed scene."""

import numpy as np
import torch

from unrio.model.augment import Augment, flip_bins, mirror_spectrum
from unrio.model.losses import directions, ego_doppler
from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig, spectrum_cube
from unrio.radar.synth import point_targets_iq

SPEC = SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=64)


def _cube(radar, az, vel, range_m=1.5):
    iq = point_targets_iq(radar, [{"range_m": range_m, "velocity_mps": vel, "azimuth_rad": az, "amplitude": 100.0}])
    return torch.view_as_real(torch.from_numpy(spectrum_cube(iq, radar, SPEC)).contiguous())


def _phase_spread(a, b):
    za, zb = torch.view_as_complex(a.contiguous()), torch.view_as_complex(b.contiguous())
    strong = zb.abs() > 0.2 * zb.abs().max()
    ratio = za[strong] * zb[strong].conj()
    return float(torch.angle(ratio * ratio[0].conj()).abs().max())  # 0 if a single per-target constant


def _assert_same_up_to_phase(a, b):
    """Magnitudes equal to 1 % of the peak (the residual: range migration between the TX slots, which the
    mirror swaps), phases equal up to one per-target constant on the strong bins."""
    za, zb = torch.view_as_complex(a.contiguous()), torch.view_as_complex(b.contiguous())
    assert float((za.abs() - zb.abs()).abs().max()) < 1e-2 * float(zb.abs().max())
    assert _phase_spread(a, b) < 0.05


def test_azimuth_flip_equals_mirrored_scene():
    """Exact for an on-bin Doppler (off-bin, the TDM-compensation residual of the outer TX slots — which
    the mirror swaps — perturbs sidelobes by ~1 % of the peak)."""
    radar = preset("iq1m-indoor")
    vel = 10 * radar.velocity_resolution_mps
    a = _cube(radar, np.deg2rad(25.0), vel)
    b = _cube(radar, np.deg2rad(-25.0), vel)
    _assert_same_up_to_phase(mirror_spectrum(a, 2, 8), b)
    assert _phase_spread(flip_bins(a, 2), b) > 0.3  # without the phase ramp the phases are not physical


def test_doppler_flip_equals_reversed_motion():
    radar = preset("iq1m-indoor")
    vel = 12 * radar.velocity_resolution_mps
    span_s = (radar.chirp_loops - 1) * radar.chirp_period_s
    a = _cube(radar, np.deg2rad(10.0), vel)
    # the time-reversed scene starts where the original ends and moves back
    b = _cube(radar, np.deg2rad(10.0), -vel, range_m=1.5 + vel * span_s)
    _assert_same_up_to_phase(mirror_spectrum(a, 0, radar.chirp_loops), b)


def test_azimuth_flip_keeps_doppler_label_consistent():
    """Flipping the cube with v_y → −v_y and the label grid: the augmented true-Doppler image still equals
    the ego projection −v'·u of the augmented velocity."""
    u, vis = directions((8, 32))
    v = torch.tensor([0.7, 0.4, 0.05])
    dop = ego_doppler(v[None], u)[0]
    s = {"spectrum": torch.randn(64, 2, 8, 16, 2), "v_radar": v, "depth_m": torch.rand(8, 32),
         "doppler_true_mps": dop}
    aug = Augment(azimuth_flip=1.0, doppler_flip=0.0, amplitude_sigma=0.0, phase_rotation=False)
    out = aug(s, np.random.default_rng(0))
    assert torch.allclose(out["v_radar"], torch.tensor([0.7, -0.4, 0.05]))
    expect = ego_doppler(out["v_radar"][None], u)[0]
    assert torch.allclose(out["doppler_true_mps"][vis], expect[vis], atol=1e-6)
    assert torch.equal(out["depth_m"], flip_bins(s["depth_m"], -1))
    both = Augment(azimuth_flip=1.0, doppler_flip=1.0, amplitude_sigma=0.0, phase_rotation=False)(
        s, np.random.default_rng(0))
    assert torch.allclose(both["doppler_true_mps"][vis], ego_doppler(both["v_radar"][None], u)[0][vis], atol=1e-6)


def test_amplitude_and_phase_keep_magnitude_pattern():
    s = {"spectrum": torch.randn(8, 2, 8, 16, 2), "v_radar": torch.zeros(3)}
    out = Augment(azimuth_flip=0.0, doppler_flip=0.0)(s, np.random.default_rng(1))
    ma = torch.view_as_complex(s["spectrum"]).abs()
    mb = torch.view_as_complex(out["spectrum"].contiguous()).abs()
    ratio = mb / ma
    assert torch.allclose(ratio, ratio.flatten()[0].expand_as(ratio), rtol=1e-4)
    assert 0.5 <= float(ratio.flatten()[0]) <= 2.0
