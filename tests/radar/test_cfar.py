"""CFAR point cloud: detector statistics, single-target geometry, lobe/range gates, typical scene figures."""

import numpy as np
import pytest

from unrio.radar.cfar import CfarConfig, PointCloudExtractor, cfar_2d
from unrio.radar.config import preset
from unrio.radar.synth import point_targets_iq, static_scene_targets

CFG = preset("iq1m-indoor")




@pytest.mark.parametrize("mode", ["ca", "caso"])
def test_false_alarm_rate_on_noise_and_strong_cell_detected(mode):
    rng = np.random.default_rng(0)
    p = rng.exponential(1.0, (64, 256))  # |complex Gaussian|² noise
    p[20, 100] = 300.0
    cfg = CfarConfig(mode=mode, threshold_db=12.0, peak_grouping=False)
    det, noise = cfar_2d(p, cfg)
    assert det[20, 100]
    det[20, 100] = False
    # CA with N≈200 training cells: P_fa ≈ exp(−T) = exp(−15.8) ≈ 1e-7; CASO (smaller half) is looser.
    assert det.mean() < 2e-3
    assert np.median(noise) == pytest.approx(1.0, rel=0.2 if mode == "ca" else 0.35)


def test_edges_and_zero_doppler_excluded():
    p = np.ones((64, 256))
    p[10, 2] = p[10, 250] = p[32, 100] = 1e4
    det, _ = cfar_2d(p, CfarConfig(exclude_near_bins=6, exclude_far_bins=10, exclude_zero_doppler_bins=1))
    assert not det[10, 2] and not det[10, 250] and not det[32, 100]
    det, _ = cfar_2d(p, CfarConfig(exclude_near_bins=0, exclude_far_bins=0, exclude_zero_doppler_bins=-1))
    assert det[10, 2] and det[10, 250] and det[32, 100]


def test_single_target_point_geometry():
    tgt = dict(range_m=4.0, velocity_mps=-0.6, azimuth_rad=np.radians(25.0), elevation_rad=np.radians(10.0),
               amplitude=1.0)
    iq = point_targets_iq(CFG, [tgt], noise_std=0.05, seed=1)
    pts = PointCloudExtractor(CFG)(1.5, iq)
    assert pts.t_s == 1.5 and len(pts.doppler) == 1
    x, y, z = pts.xyz[0]
    r = np.linalg.norm(pts.xyz[0])
    assert r == pytest.approx(4.0, abs=CFG.range_resolution_m)
    assert np.degrees(np.arctan2(y, x)) == pytest.approx(25.0, abs=1.0)
    assert np.degrees(np.arcsin(z / r)) == pytest.approx(10.0, abs=3.0)  # 2-row elevation aperture
    assert pts.doppler[0] == pytest.approx(-0.6, abs=0.25 * CFG.velocity_resolution_mps)
    assert pts.snr[0] > 30.0


def test_lobe_and_range_gates():
    tgts = [dict(range_m=3.0, velocity_mps=-0.5, azimuth_rad=np.radians(72.0)),
            dict(range_m=3.0, velocity_mps=0.4, azimuth_rad=np.radians(-20.0)),
            dict(range_m=7.0, velocity_mps=0.3, azimuth_rad=np.radians(5.0))]
    iq = point_targets_iq(CFG, tgts, noise_std=0.05, seed=2)
    pts = PointCloudExtractor(CFG, CfarConfig(max_range_m=5.0))(0.0, iq)
    assert len(pts.doppler) == 1
    assert pts.doppler[0] == pytest.approx(0.4, abs=0.02)


def test_typical_scene_points_and_share_kept():
    ex = PointCloudExtractor(CFG)
    n_pts, share = [], []
    for i in range(3):
        iq = point_targets_iq(CFG, static_scene_targets(60, i, [1.0, 0.0, 0.0]), noise_std=0.05, seed=i)
        pts = ex(0.05 * i, iq)
        assert np.isfinite(pts.xyz).all() and np.isfinite(pts.doppler).all()
        n_pts.append(len(pts.doppler))
        share.append(ex.last.share_kept)
    # 60 scatterers → ~35–50 points (merged cells / zero-Doppler notch), 0.2–0.3 % of bins
    assert 20 <= np.mean(n_pts) <= 60
    assert np.mean(share) < 0.01
    print(f"points/frame {np.mean(n_pts):.1f}, share of range–Doppler bins kept {100 * np.mean(share):.2f} %")


def test_noise_only_frame_gives_few_points():
    rng = np.random.default_rng(3)
    iq = ((rng.standard_normal(CFG.iq_shape) + 1j * rng.standard_normal(CFG.iq_shape)) * 0.1).astype(np.complex64)
    pts = PointCloudExtractor(CFG)(0.0, iq)
    assert len(pts.doppler) <= 3


def test_fast_range_doppler_matches_reference():
    from unrio.radar.spectrum import range_doppler

    iq = point_targets_iq(CFG, static_scene_targets(10, 5, [0.5, 0.2, 0.0]), noise_std=0.05, seed=5)
    ex = PointCloudExtractor(CFG)
    ref = range_doppler(iq, CFG, ex.spec)
    fast = ex.range_doppler(iq)
    assert fast.dtype == np.complex64 and fast.shape == ref.shape
    assert np.abs(fast - ref).max() <= 1e-5 * np.abs(ref).max()
    a = ex(0.0, iq)
    b = PointCloudExtractor(CFG, CfarConfig(fft_backend="reference"))(0.0, iq)
    assert np.allclose(a.xyz, b.xyz, atol=1e-4) and np.allclose(a.doppler, b.doppler, atol=1e-5)
