import pytest
import torch

from unrio.model.config import load_model_config
from unrio.model.network import UnrioNet
from unrio.radar.config import preset


def _input(cfg, radar, b=2):
    g = cfg.geometry(radar)
    return {"spectrum": torch.randn(b, *g.cube_shape, 2)}


def test_output_shapes_iq1m_and_coloradar():
    cfg = load_model_config("tiny")
    model = UnrioNet(cfg).eval()
    for name in ("iq1m-indoor", "iq1m-outdoor", "coloradar"):
        out = model(_input(cfg, preset(name)))
        for k in ("depth", "doppler", "depth_logvar", "doppler_logvar"):
            assert out[k].shape == (2, 8, 32), k
        assert out["velocity"].shape == (2, 3) and out["velocity_logvar"].shape == (2, 3)
        assert out["speed"].shape == (2,) and out["direction"].shape == (2, 3)
        assert all(torch.isfinite(v).all() for v in out.values())


def test_grt_variant_has_no_uncertainty_and_heads_select():
    cfg = load_model_config("tiny", encoding="grt", uncertainty=False, doppler_uncertainty=False)
    model = UnrioNet(cfg).eval()
    out = model(_input(cfg, preset("iq1m-indoor")))
    assert set(out) == {"depth", "doppler", "velocity", "speed", "direction"}
    assert not hasattr(model, "unc_decoder") and not model.uncertainty_parameters()
    full = UnrioNet(load_model_config("tiny")).eval()
    assert set(full(_input(full.cfg, preset("iq1m-indoor")), heads=("velocity",))) == {"velocity", "speed", "direction"}


def test_cpu_and_paper_presets_resolve():
    cpu = load_model_config("cpu")
    g = cpu.geometry(preset("iq1m-indoor"))
    assert g.cube_shape == (64, 2, 8, 128) and abs(g.v_max_mps - 1.219) < 1e-3
    assert cpu.geometry(preset("coloradar")).cube_shape == (128, 2, 8, 128)
    paper = load_model_config("paper")
    assert paper.angle_padding == (64, 64) and paper.encoder_layers == 4 and paper.decoder_layers == 4
    assert paper.geometry(preset("iq1m-indoor")).cube_shape == (64, 64, 64, 256)


def test_overfit_few_samples():
    """A tiny model drives the velocity L1 on 4 fixed random samples down by ≥ 5× in 100 Adam steps."""
    torch.manual_seed(0)
    cfg = load_model_config("tiny")
    model = UnrioNet(cfg)
    x = _input(cfg, preset("iq1m-indoor"), b=4)
    target = torch.tensor([[0.5, 0.1, 0.0], [-0.3, 0.4, 0.05], [0.8, -0.2, 0.0], [0.1, 0.0, -0.1]])
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(100):
        loss = (model(x, heads=("velocity",))["velocity"] - target).abs().sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0] / 5, (losses[0], losses[-1])


@pytest.mark.parametrize("encoding", ["log_phase", "grt"])
def test_tokenizer_matmul_patches_equal_the_strided_convolution(encoding):
    """The tokenizer's fused encode-into-patches + matrix product is the Conv2d patch projection (reference)."""
    from unrio.model.tokenizer import SpectrumTokenizer, encode_spectrum

    torch.manual_seed(0)
    in_ch = 2 * 8 * (3 if encoding == "log_phase" else 2)
    tk = SpectrumTokenizer(in_ch, (8, 16), 32, encoding, 6)
    x = torch.randn(3, 64, 2, 8, 32, 2)
    x[1] = 0.0  # an all-zero frame goes through the same floors
    enc = encode_spectrum(x, encoding)
    b, d, e, a, r, c = enc.shape
    ref = tk.proj(enc.permute(0, 2, 3, 5, 1, 4).reshape(b, e * a * c, d, r)).flatten(2).transpose(1, 2)
    ref = ref + tk.position(*tk.grid(d, r), ref.device)
    got = tk(x)
    assert got.shape == (3, 8 * 2 + 1, 32)  # (64 / 8) × (32 / 16) patches + readout
    assert torch.allclose(got[:, :-1], ref, atol=1e-5, rtol=1e-5)
