"""The Python-driven Levenberg-Marquardt (graph/solver.py) against a known optimum and GTSAM's own."""

import gtsam
import numpy as np

from platoon_slam.geometry import rotations, se3
from platoon_slam.graph import platoon_graph3d as g3
from platoon_slam.graph.solver import levenberg_marquardt


def _random_pose(rng, scale=1.0):
    return se3.from_xyz_rpy(*rng.normal(0, scale, 3), *rng.normal(0, 0.3, 3))


def test_recovers_a_consistent_pose_chain_exactly():
    rng = np.random.default_rng(1)
    truth = [np.eye(4)]
    for _ in range(9):
        truth.append(truth[-1] @ _random_pose(rng))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(truth[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    for k in range(9):
        step = se3.inverse(truth[k]) @ truth[k + 1]
        graph.add(gtsam.BetweenFactorPose3(k, k + 1, gtsam.Pose3(step), gtsam.noiseModel.Isotropic.Sigma(6, 0.01)))
    for k, T in enumerate(truth):
        values.insert(k, gtsam.Pose3(T @ _random_pose(rng, 0.2) if k else T))
    result = levenberg_marquardt(graph, values)
    for k, T in enumerate(truth):
        np.testing.assert_allclose(result.atPose3(k).matrix(), T, atol=1e-7)


def test_same_optimum_as_gtsams_optimizer_with_robust_and_python_factors():
    """Cauchy-kernel registrations, Python attitude and ground-contact factors, a bias variable:
    the graph the 6-DoF mapper builds, on random data, solved both ways."""
    rng = np.random.default_rng(2)
    n = 12
    truth = [np.eye(4)]
    for _ in range(n - 1):
        truth.append(truth[-1] @ se3.from_xyz_rpy(0.8, 0.0, 0.0, 0.0, rng.normal(0, 0.05), rng.normal(0, 0.1)))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(truth[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)))
    bias = gtsam.symbol("b", 0)
    values.insert(bias, gtsam.Rot3())
    graph.add(gtsam.PriorFactorRot3(bias, gtsam.Rot3(), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    cauchy = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), gtsam.noiseModel.Isotropic.Sigma(6, 0.02)
    )
    for k in range(n):
        roll, pitch, _ = rotations.to_rpy(truth[k][:3, :3])
        graph.add(g3._attitude(k, bias, (roll + rng.normal(0, 0.01), pitch + rng.normal(0, 0.01)), 0.01))
        values.insert(k, gtsam.Pose3(truth[k] @ _random_pose(rng, 0.05)))
        if k:
            step = se3.inverse(truth[k - 1]) @ truth[k] @ _random_pose(rng, 0.01)
            if k == 5:  # one registration far off: the kernel must let it go the same way in both
                step = step @ se3.from_xyz_rpy(0.5, 0.3, 0.0, 0.0, 0.0, 0.2)
            graph.add(gtsam.BetweenFactorPose3(k - 1, k, gtsam.Pose3(step), cauchy))
            graph.add(g3._ground_contact(k - 1, k, 0.02))
    ours = levenberg_marquardt(graph, values)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    reference = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    assert abs(graph.error(ours) - graph.error(reference)) < 1e-9 * max(graph.error(reference), 1.0)
    for k in range(n):
        np.testing.assert_allclose(ours.atPose3(k).matrix(), reference.atPose3(k).matrix(), atol=1e-6)
    assert graph.error(ours) < 0.01 * graph.error(values)  # and it did optimise


def test_a_kilometre_chain_that_bends_at_almost_no_cost_converges():
    """1,200 steps of 0.85 m whose roll and pitch are known far better than their heading: the
    chain's bending costs so little against its stiffest directions that the Hessian is
    numerically singular (Cholesky of it stopped the end 15 m off). Exact measurements, so the
    optimum is the truth; the start is a 0.15 degree-per-step heading walk, 17 m off at the end."""
    n, rng = 1200, np.random.default_rng(0)
    truth = [np.eye(4)]
    for k in range(n - 1):
        truth.append(truth[-1] @ se3.from_xyz_rpy(0.85, 0.0, 0.0, 0.0, 0.0, 0.1 * np.sin(k / 40)))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    gauge = gtsam.noiseModel.Diagonal.Sigmas(np.array([10.0, 10.0, 1e-6, 1e-6, 1e-6, 1e-6]))
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(truth[0]), gauge))
    step_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-6, 1e-6, np.radians(0.035), 0.01, 0.01, 0.01]))
    start = truth[0]
    for k in range(n):
        if k:
            step = se3.inverse(truth[k - 1]) @ truth[k]
            graph.add(gtsam.BetweenFactorPose3(k - 1, k, gtsam.Pose3(step), step_noise))
            start = start @ step @ se3.from_xyz_rpy(0, 0, 0, 0, 0, np.radians(rng.normal(0, 0.15)))
        values.insert(k, gtsam.Pose3(start))
    assert np.linalg.norm(start[:3, 3] - truth[-1][:3, 3]) > 10.0
    result = levenberg_marquardt(graph, values)
    for k in (n // 2, n - 1):
        np.testing.assert_allclose(result.atPose3(k).translation(), truth[k][:3, 3], atol=1e-4)
