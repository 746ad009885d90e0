"""Synchronizer: IMU bundles tile time with interpolated boundaries; GT interpolated (SLERP) or flagged."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from unrio_dataset_fixtures import T0, imu_signal, trajectory, write_iq1m_trace

from unrio.datasets.roverd.trace import RoverdTrace
from unrio.datasets.sync import Synchronizer, imu_between, interpolate_poses
from unrio.types import ImuSamples


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    root = tmp_path_factory.mktemp("sync") / "t"
    # frames 0 and 5 outside the GT span; frame 3 inside the span but without a pose row
    write_iq1m_trace(root, n_frames=6, pose_mask=np.array([0, 1, 1, 0, 1, 0], bool),
                     valid=np.array([1, 1, 0, 1, 1, 1], bool))
    return RoverdTrace(root)


def test_imu_bundles_tile_time_with_interpolated_boundaries(trace):
    sync = Synchronizer(trace)
    bundles = list(sync)
    assert len(bundles) == 6 and [b.index for b in bundles] == list(range(6))
    for prev, b in zip(bundles, bundles[1:], strict=False):
        assert b.t_prev_s == prev.t_s
        assert b.imu.t_s[0] == prev.imu.t_s[-1] == prev.t_s
        np.testing.assert_allclose(b.imu.acc[0], prev.imu.acc[-1])
    for b in bundles:
        assert b.imu_complete
        assert b.imu.t_s[0] == b.t_prev_s and b.imu.t_s[-1] == b.t_s
        assert np.all(np.diff(b.imu.t_s) > 0)
        acc, gyro = imu_signal(b.imu.t_s)  # affine signal: interpolation is exact
        np.testing.assert_allclose(b.imu.acc, acc, atol=2e-5)
        np.testing.assert_allclose(b.imu.gyro, gyro, atol=2e-5)
        # interior samples are the recorded 100 Hz ones: 5 per 50 ms frame (± boundary coincidence)
        assert 4 <= len(b.imu) - 2 <= 5
    # every recorded sample in (t_prev(0), t_last] appears exactly once across bundles
    interior = np.concatenate([b.imu.t_s[1:-1] for b in bundles])
    imu = trace.imu()
    inside = imu.t_s[(imu.t_s > bundles[0].t_prev_s) & (imu.t_s < bundles[-1].t_s)]
    assert np.setdiff1d(inside, np.concatenate([interior, [b.t_s for b in bundles]])).size == 0


def test_gt_exact_interpolated_and_flagged(trace):
    sync = Synchronizer(trace)
    bundles = list(sync)
    status = [b.gt_status for b in bundles]
    assert status == ["outside_span", "exact", "exact", "interpolated", "exact", "outside_span"]
    assert bundles[0].gt is None and bundles[5].gt is None
    assert sync.n_outside_gt == 2 and sync.n_invalid == 1
    truth = trajectory(np.array([bundles[3].t_s]))
    g = bundles[3].gt
    np.testing.assert_allclose(g["p_world_radar"], truth["pos"][0], atol=1e-9)
    np.testing.assert_allclose(g["R_world_radar"], truth["rot"][0], atol=1e-9)  # SLERP of a constant yaw rate
    assert not bundles[2].valid


def test_skip_invalid_keeps_imu_tiling(trace):
    sync = Synchronizer(trace, skip_invalid=True)
    bundles = list(sync)
    assert [b.index for b in bundles] == [0, 1, 3, 4, 5] and len(sync) == 5
    b3 = bundles[2]
    assert b3.t_prev_s == bundles[1].t_s and len(b3.imu) >= 10  # covers the skipped frame's interval too


def test_imu_not_extrapolated():
    t = T0 + np.arange(10) * 0.01
    acc, gyro = imu_signal(t)
    imu = ImuSamples(t, acc, gyro)
    s, complete = imu_between(imu, T0 - 0.05, T0 + 0.035)
    assert not complete and s.t_s[0] == T0 and s.t_s[-1] == pytest.approx(T0 + 0.035)
    s, complete = imu_between(imu, T0 + 1, T0 + 2)
    assert not complete and len(s) == 0


def test_slerp_midpoint():
    R = Rotation.from_euler("z", [[0.0], [1.0]]).as_matrix()
    vals, inside = interpolate_poses(np.array([0.0, 1.0]), np.zeros((2, 3)), R, np.array([0.25, 2.0]))
    np.testing.assert_allclose(vals["R_world_radar"][0], Rotation.from_euler("z", 0.25).as_matrix(), atol=1e-12)
    assert inside.tolist() == [True, False] and np.isnan(vals["p_world_radar"][1]).all()
