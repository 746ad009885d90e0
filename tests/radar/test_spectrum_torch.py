"""The batched torch path agrees with the numpy reference (relative error < 1e-4 on magnitudes)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from unrio.errors import FormatError  # noqa: E402
from unrio.radar import spectrum as sp  # noqa: E402
from unrio.radar import spectrum_torch as tsp  # noqa: E402
from unrio.radar.config import preset  # noqa: E402
from unrio.radar.synth import example_targets, point_targets_iq  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _batch(cfg, b, seed=0):
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((b,) + cfg.iq_shape) + 1j * rng.standard_normal((b,) + cfg.iq_shape)
    sig = point_targets_iq(cfg, example_targets(cfg))
    return (sig[None] + 5 * noise).astype(np.complex64)


def _rel_mag_err(a, b):
    return float(np.abs(np.abs(a) - np.abs(b)).max() / np.abs(b).max())


SPECS = [
    sp.SpectrumConfig(elevation_size=4, azimuth_size=16),
    sp.SpectrumConfig(elevation_size=2, azimuth_size=8, dc_removal=False, tdm_compensation=False),
    sp.SpectrumConfig(elevation_size=3, azimuth_size=9, range_window=True, doppler_window=True, range_crop=70),
    sp.SpectrumConfig(elevation_size=16, azimuth_size=64, range_crop=32),
]


@pytest.mark.parametrize("method", ["matmul", "fft"])
@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"{s.elevation_size}x{s.azimuth_size}")
def test_torch_matches_numpy_batched(spec, method):
    cfg = preset("iq1m-indoor")
    iq = _batch(cfg, 3)
    ref = sp.spectrum_cube(iq, cfg, spec)
    mod = tsp.TorchSpectrum(cfg, spec, angle_method=method)
    with torch.inference_mode():
        out = mod(torch.from_numpy(iq))
    assert tuple(out.shape) == ref.shape and out.dtype == torch.complex64 and out.is_contiguous()
    assert _rel_mag_err(out.numpy(), ref) < 1e-4
    assert mod.out_shape == ref.shape[1:]


@pytest.mark.parametrize("name", ["iq1m-outdoor", "iq1m-bike", "coloradar"])
def test_torch_matches_numpy_presets_and_single_frame(name):
    cfg = preset(name)
    iq = _batch(cfg, 1)[0]
    spec = sp.SpectrumConfig(elevation_size=4, azimuth_size=16)
    ref = sp.spectrum_cube(iq, cfg, spec)
    out = tsp.TorchSpectrum(cfg, spec)(iq)                      # numpy in, single frame → no batch axis
    assert tuple(out.shape) == ref.shape
    assert _rel_mag_err(out.numpy(), ref) < 1e-4


def test_torch_encoders_match_numpy():
    cfg = preset("iq1m-indoor")
    spec = sp.SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=16)
    cube = sp.spectrum_cube(_batch(cfg, 2), cfg, spec)
    t = torch.from_numpy(cube)
    lp, g = tsp.encode_log_phase_torch(t), tsp.encode_grt_torch(t, scale=1e-3)
    assert lp.shape == cube.shape + (3,) and g.shape == cube.shape + (2,) and lp.dtype == torch.float32
    np.testing.assert_allclose(lp.numpy(), sp.encode_log_phase(cube), atol=2e-5)
    ref_g = sp.encode_grt(cube, scale=1e-3)
    np.testing.assert_allclose(g[..., 0].numpy(), ref_g[..., 0], rtol=1e-5)
    dphi = np.abs(g[..., 1].numpy() - ref_g[..., 1])
    assert np.all(np.minimum(dphi, 2 * np.pi - dphi) < 1e-5)


def test_torch_bad_input_raises_format_error():
    cfg = preset("iq1m-indoor")
    mod = tsp.TorchSpectrum(cfg, sp.SpectrumConfig(elevation_size=2, azimuth_size=8))
    with pytest.raises(FormatError, match=r"\(B, 64, 3, 4, 256\)"):
        mod(torch.zeros((2, 64, 3, 4, 128), dtype=torch.complex64))
    with pytest.raises(FormatError, match=r"\(B, 64, 3, 4, 256\)"):
        mod(np.zeros(cfg.iq_shape, np.float32))
    with pytest.raises(FormatError, match="padding"):
        tsp.TorchSpectrum(cfg, sp.SpectrumConfig(elevation_size=1, azimuth_size=8))


def test_spectrum_cube_torch_helper():
    cfg = preset("iq1m-indoor")
    spec = sp.SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=8)
    iq = _batch(cfg, 1)[0]
    out = tsp.spectrum_cube_torch(iq, cfg, spec, device="cpu")
    assert _rel_mag_err(out.numpy(), sp.spectrum_cube(iq, cfg, spec)) < 1e-4
