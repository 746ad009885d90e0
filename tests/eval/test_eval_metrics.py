"""unrio.eval.metrics agrees with evo's own main_ape / main_rpe on the same trajectories."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.eval.metrics import (
    IDEAL_COVERAGE,
    aligned_trajectory,
    evaluate_trajectory,
    evaluate_velocity,
    reliability_curve,
    to_evo,
)
from unrio.odometry.state import EstimatedTrajectory


def _traj(t, p, yaw, pitch=None):
    e = np.zeros((len(t), 3))
    e[:, 2] = yaw
    if pitch is not None:
        e[:, 1] = pitch
    q = Rotation.from_euler("xyz", e).as_quat()
    return EstimatedTrajectory(np.asarray(t, float), np.asarray(p, float), np.roll(q, 1, axis=1))


def _pair(seed=0, planar=True, n=600):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    p = np.column_stack([8 * np.cos(t / 5), 5 * np.sin(t / 4), 0.0 * t if planar else 0.3 * np.sin(t)])
    yaw = np.unwrap(np.arctan2(np.gradient(p[:, 1]), np.gradient(p[:, 0])))
    ref = _traj(t, p, yaw)
    # estimate: a drifting copy in a rotated, shifted world frame
    drift = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    if planar:
        drift[:, 2] = 0
    Rw = Rotation.from_euler("z", 0.7).as_matrix()
    pe = (p + drift) @ Rw.T + np.array([3.0, -2.0, 0.0 if planar else 0.5])
    est = _traj(t + rng.uniform(-0.002, 0.002, n), pe, yaw + 0.7 + np.cumsum(rng.normal(0, 0.002, n)),
                None if planar else 0.02 * np.sin(t))
    return est, ref


def _oracle(est, ref, plane):
    import evo.main_ape as main_ape
    import evo.main_rpe as main_rpe
    from evo.core import metrics, sync
    from evo.core.units import Unit

    r, e = sync.associate_trajectories(to_evo(ref), to_evo(est), max_diff=0.01)
    if plane is not None:
        r.project(plane)
        e.project(plane)
    ape = main_ape.ape(copy.deepcopy(r), copy.deepcopy(e), metrics.PoseRelation.translation_part,
                       align=True, correct_scale=False)
    rpe = main_rpe.rpe(copy.deepcopy(r), copy.deepcopy(e), metrics.PoseRelation.translation_part, delta=10.0,
                       delta_unit=Unit.meters, all_pairs=False, pairs_from_reference=True)
    return ape, rpe, r.num_poses


@pytest.mark.parametrize("mode", ["3d", "2d"])
def test_matches_evo_main_ape_and_rpe(mode):
    from evo.core.trajectory import Plane

    est, ref = _pair(seed=1, planar=(mode == "2d"))
    m = evaluate_trajectory(est, ref, mode=mode)
    ape, rpe, n = _oracle(est, ref, Plane.XY if mode == "2d" else None)
    assert m.n_matched == n == 600
    assert m.ape_rmse_m == pytest.approx(ape.stats["rmse"], rel=1e-9, abs=1e-12)
    assert m.rpe_rmse_m == pytest.approx(rpe.stats["rmse"], rel=1e-9, abs=1e-12)
    assert m.n_rpe_pairs == len(rpe.np_arrays["error_array"]) > 3
    # the alignment undoes the estimate's world rotation of 0.7 rad about z
    R = np.asarray(m.align_R)
    assert np.arctan2(R[1, 0], R[0, 0]) == pytest.approx(-0.7, abs=0.05)
    assert m.ape_rmse_m < 0.5 and m.ref_length_m > 40


def test_planar_alignment_is_proper_rotation_about_z():
    est, ref = _pair(seed=2, planar=True)
    m = evaluate_trajectory(est, ref, mode="2d")
    R = np.asarray(m.align_R)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert R[2, 2] == pytest.approx(1.0)
    al = aligned_trajectory(est, m)
    assert np.allclose(al.p[:, 2], 0.0)


def test_short_path_has_no_rpe_pairs_and_unmatched_stamps_raise():
    t = np.arange(20) * 0.1
    p = np.column_stack([0.1 * t, 0 * t, 0 * t])
    ref = _traj(t, p, 0 * t)
    m = evaluate_trajectory(ref, ref, mode="3d")
    assert m.n_rpe_pairs == 0 and np.isnan(m.rpe_rmse_m) and m.ape_rmse_m == pytest.approx(0, abs=1e-9)
    from unrio.errors import EstimationError

    with pytest.raises(EstimationError, match="matching"):
        evaluate_trajectory(_traj(t + 100, p, 0 * t), ref)


def test_velocity_metrics_coverage_and_nll():
    rng = np.random.default_rng(0)
    n = 20000
    sig = np.array([0.05, 0.1, 0.2])
    gt = rng.normal(0, 1, (n, 3))
    est = gt + rng.normal(0, 1, (n, 3)) * sig
    cov = np.broadcast_to(np.diag(sig ** 2), (n, 3, 3)).copy()
    est[5] = np.nan
    m = evaluate_velocity(est, gt, cov)
    assert m.n_valid == n - 1
    assert np.allclose(m.rmse, sig, rtol=0.03)
    assert np.allclose(m.coverage_1s, IDEAL_COVERAGE[1], atol=0.015)
    assert np.allclose(m.coverage_2s, IDEAL_COVERAGE[2], atol=0.01)
    expected_nll = 0.5 * (3 + np.log(np.prod(sig ** 2)) + 3 * np.log(2 * np.pi))
    assert m.nll == pytest.approx(expected_nll, abs=0.03)
    # over-confident covariance: lower coverage, higher NLL
    m2 = evaluate_velocity(est, gt, cov / 16)
    assert max(m2.coverage_1s) < 0.3 and m2.nll > m.nll
    assert evaluate_velocity(est, gt).coverage_1s is None
    lv, obs = reliability_curve(est - gt, np.broadcast_to(sig, (n, 3)))
    assert np.allclose(obs[np.isfinite(obs)], lv[np.isfinite(obs)], atol=0.02)
