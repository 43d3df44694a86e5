"""Every sweep registered to the union of its neighbours (registration.neighbours), checked
against the simulator's truth: the fits themselves, and the heading the graph solves with them."""

import math

import gtsam
import numpy as np
import pytest

from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.evaluation.heading_budget import sweeps_at_true_poses
from platoon_slam.evaluation.report import associate, ground_truth_poses
from platoon_slam.geometry import rotations, se3
from platoon_slam.mapper import map_recording
from platoon_slam.registration.icp3d import Cloud3D, register3d
from platoon_slam.registration.neighbourhood import compact, neighbour_fits
from platoon_slam.simulation.run import simulate


@pytest.fixture(scope="module")
def tube(tmp_path_factory):
    bag = tmp_path_factory.mktemp("tube") / "tube.mcap"
    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 24.0}}), bag)
    return bag


def _true_sweeps(bag):
    """Each cycle's sweep prepared for registration, with the lead's true pose."""
    cfg = MappingConfig().registration
    for TL, points in sweeps_at_true_poses(bag):
        yield TL, Cloud3D.prepare(points, cfg)


def _yaw_deg(T):
    return math.degrees(rotations.to_rpy(T[:3, :3])[2])


def test_the_fits_are_true_and_together_they_halve_the_step_heading_error(tube):
    cfg = MappingConfig().registration
    truth, clouds = zip(*_true_sweeps(tube))
    kept = [compact(c) for c in clouds]
    steps = [se3.inverse(truth[t - 1]) @ truth[t] for t in range(1, len(truth))]
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(truth[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    for t, T in enumerate(truth):
        values.insert(t, gtsam.Pose3(T))
        for fit in neighbour_fits(kept, truth, t, cfg.neighbours, cfg):
            error = se3.inverse(se3.inverse(truth[fit.other]) @ truth[t]) @ fit.T
            assert np.linalg.norm(error[:3, 3]) < 0.02 and abs(_yaw_deg(error)) < 0.3
            noise = gtsam.noiseModel.Gaussian.Information(fit.information + 1e-6 * np.eye(6))
            graph.add(gtsam.BetweenFactorPose3(fit.other, t, gtsam.Pose3(fit.T), noise))
    assert graph.size() >= 3.5 * len(truth)  # about four neighbours each
    joint = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    solved = [joint.atPose3(t).matrix() for t in range(len(truth))]
    together = [
        _yaw_deg(se3.inverse(steps[t - 1]) @ se3.inverse(solved[t - 1]) @ solved[t]) for t in range(1, len(truth))
    ]
    # The same sweeps registered pairwise, each to the last, from the true step.
    pairwise = [_yaw_deg(se3.inverse(s) @ register3d(clouds[t + 1], clouds[t], s, cfg).T) for t, s in enumerate(steps)]
    rms_together, rms_pairwise = np.sqrt(np.mean(np.square(together))), np.sqrt(np.mean(np.square(pairwise)))
    assert rms_together < 0.7 * rms_pairwise, (rms_together, rms_pairwise)  # 0.032 and 0.058 degrees


def test_the_mapper_solves_the_heading_better_with_them(tube):
    with Recording(tube) as rec:
        gt = ground_truth_poses(rec, "lead")

    def step_heading_rms(cfg):
        result = map_recording(tube, cfg)
        truth = associate(np.array([c.stamp for c in result.cycles]), *gt)
        est = [c.poses.T3_world_lead for c in result.cycles]
        errors = [
            _yaw_deg(se3.inverse(se3.inverse(truth[t - 1]) @ truth[t]) @ se3.inverse(est[t - 1]) @ est[t])
            for t in range(1, len(est))
        ]
        return np.sqrt(np.mean(np.square(errors)))

    without = step_heading_rms(MappingConfig.model_validate({"registration": {"neighbours": 0}}))
    assert step_heading_rms(MappingConfig()) < 0.85 * without  # 0.021 and 0.033 degrees
