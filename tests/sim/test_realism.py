"""The realism statistics (benchmarks/realism_stats.py): on the real recordings they reproduce
``../shared/notes/realism.md``; on a short fixed-seed simulated trace CNR and outlier share are on target."""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import realism_stats as rs  # noqa: E402

OPENRADAR = rs.REALDATA / "OpenRadar" / "doppler_example_1.npy"
BAG = rs.REALDATA / "rio" / "ti_mmwave_rospkg_demo.bag"


@pytest.mark.skipif(not OPENRADAR.is_file(), reason=f"real OpenRadar frames not present at {OPENRADAR.parent}")
def test_openradar_statistics_match_realism_notes():
    iq = rs.openradar_frame(OPENRADAR)
    assert iq.shape == (128, 8, 128)
    p_raw, p_proc = rs.range_doppler_map(iq, False), rs.range_doppler_map(iq, True)
    cnr, p90 = rs.static_cnr_db(p_raw)
    assert cnr == pytest.approx(32.6, rel=0.1) and p90 == pytest.approx(38.8, rel=0.1)
    assert rs.peak_to_median_db(p_raw) == pytest.approx(59.6, rel=0.1)
    simple = rs.openradar_frame(OPENRADAR.parent / "simple_frame_1.npy")
    slopes = rs.floor_slope_db(p_proc), rs.floor_slope_db(rs.range_doppler_map(simple, True))
    assert slopes[0] == pytest.approx(1.9, rel=0.1) and slopes[1] == pytest.approx(2.5, rel=0.1)
    phase_deg, amp_db = rs.channel_error(iq.reshape(128, 2, 4, 128), rs.OPENRADAR_CONFIG)
    assert phase_deg == pytest.approx(6.1, rel=0.1)
    # realism.md's 0.87 dB amplitude error is not reproduced by its stated definition (this gives 1.24 dB:
    # the two TX groups differ by ≈ 2.3 dB); pinned here so a change of definition is noticed
    assert amp_db == pytest.approx(1.24, abs=0.05)


@pytest.mark.skipif(not BAG.is_file(), reason=f"real RIO bag not present at {BAG}")
def test_rio_bag_point_statistics_match_realism_notes():
    clouds, rate_hz = rs.rio_bag_points()
    assert len(clouds) == 412 and rate_hz == pytest.approx(10.0, rel=0.1)
    v = rs.ransac_velocities(clouds)
    st = rs.point_stats(clouds, v)
    assert st.n_frames == 201  # moving scans
    assert st.points_per_frame == pytest.approx(49.5, rel=0.1)
    assert st.gated_per_frame == pytest.approx(42.2, rel=0.1)
    assert st.az_median_deg == pytest.approx(26.3, rel=0.1)
    np.testing.assert_allclose(st.az_share, (0.28, 0.58, 0.84), rtol=0.1)
    assert st.outlier_share == pytest.approx(0.039, rel=0.1)
    assert st.outlier_by_range[-1] == pytest.approx(0.084, rel=0.1)  # beyond 9 m
    assert st.outlier_by_range[-1] > 2.5 * st.outlier_by_range[0]  # grows with range


def test_short_fixed_seed_trace_cnr_and_outliers_on_target():
    """One static frame for CNR and a few moving frames (below v_max) of two fixed test traces (forward in a room,
    lateral in a hall) through the project's CFAR: CNR 30–36 dB, static-world outliers 2–8 % (no movers)."""
    from unrio.radar.cfar import PointCloudExtractor
    from unrio.radar.config import preset
    from unrio.radar.iq import decode_iiqq
    from unrio.sim.radar import RadarSimulator, radar_pose
    from unrio.sim.suites import build_trace_world, trace_physics

    cnr, clouds, v_true = [], [], []
    for suite, idx in (("indoor-forward", 2), ("indoor-lateral", 1)):
        cfg, scene, traj, _ = build_trace_world(suite, split="test", index=idx, duration_s=8.0)
        rc = preset(cfg.radar_preset)
        T = cfg.T_body_radar()
        sim = RadarSimulator(rc, cfg.radar_sim, scene, traj, T, seed=idx,
                             physics=trace_physics(cfg, split="test", index=idx))
        rng = np.random.default_rng(0)
        cnr.append(rs.static_cnr_db(rs.range_doppler_map(decode_iiqq(sim.frame(1.0, rng)[0], rc.iq_shape),
                                                         False))[0])
        ext = PointCloudExtractor(rc)
        times = np.arange(4.0, 8.0, 0.5)
        pose = radar_pose(traj, T, times)
        for t, R, v in zip(times, pose.R, pose.v, strict=True):
            clouds.append(ext(float(t), decode_iiqq(sim.frame(float(t), rng)[0], rc.iq_shape)))
            v_true.append(R.T @ v)
    st = rs.point_stats(clouds, v_true, rc.max_velocity_mps)
    assert 30.0 <= float(np.median(cnr)) <= 36.0
    assert 0.02 <= st.outlier_share <= 0.08
    assert st.points_per_frame >= 30
