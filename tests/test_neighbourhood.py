"""Every sweep registered to the union of its neighbours (registration.neighbours), checked
against the simulator's truth: the fits themselves, and the heading the graph solves with them."""

import math

import gtsam
import numpy as np
import pytest
from scipy.spatial import cKDTree

from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.evaluation.heading_budget import sweeps_at_true_poses
from platoon_slam.evaluation.report import associate, ground_truth_poses, world_of
from platoon_slam.geometry import rotations, se3
from platoon_slam.mapper import map_recording
from platoon_slam.registration.icp3d import Cloud3D, register3d
from platoon_slam.registration.neighbourhood import compact, neighbour_fits, union_normals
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
    # 0.026 and 0.058 degrees (0.032 with pairs up to inlier_distance apart, not neighbour_distance)
    assert rms_together < 0.5 * rms_pairwise, (rms_together, rms_pairwise)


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
    with_them = step_heading_rms(MappingConfig())
    assert with_them < 0.65 * without, (with_them, without)  # 0.018 and 0.033 degrees


def test_normals_among_the_neighbours_lie_nearer_the_true_walls(tube):
    """Each sweep's normals taken again among five sweeps' points at the true poses, against
    the world mesh's (the nearest face's): closer than the sweep's own."""
    cfg = MappingConfig().registration
    truth, clouds = zip(*_true_sweeps(tube))
    kept = [compact(c) for c in clouds]
    with Recording(tube) as rec:
        mesh = world_of(rec).mesh
    faces = cKDTree(mesh.triangles_center)

    def median_error_deg(t, normals):
        _, face = faces.query(se3.transform_points(truth[t], kept[t].target.astype(float)))
        cos = np.abs(np.einsum("ij,ij->i", normals.astype(float) @ truth[t][:3, :3].T, mesh.face_normals[face]))
        return np.degrees(np.arccos(np.clip(np.median(cos), 0, 1)))

    middle = range(cfg.neighbours, len(kept) - cfg.neighbours)
    own = [median_error_deg(t, kept[t].normals) for t in middle]
    union = [median_error_deg(t, union_normals(kept, truth, t, cfg.neighbours, cfg).normals) for t in middle]
    assert np.median(union) < 0.8 * np.median(own), (np.median(union), np.median(own))  # 3.9 and 6.1 degrees


def test_a_loop_blinded_on_some_steps_still_closes(tmp_path):
    """The hallway loop with the panel blinded on 10 % of the cycles: the steps it missed rest on
    registrations that slide along the corridor by centimetres, which the neighbourhood fits,
    pairing within 4 cm, cannot see. Loosened along the way the robot went there, and the loop
    closure registered to the neighbourhood too, they let the closure pull the slide out: the end
    is about as near the truth as with every panel."""
    from platoon_slam.simulation.faults import FaultPlan, inject

    clean, blind = tmp_path / "hallway.mcap", tmp_path / "blind.mcap"
    simulate(validate({"seed": 0, "world": {"type": "hallway"}}), clean)
    inject(clean, blind, FaultPlan(seed=0, panel_dropout=0.1, corrupt_scan=0.0, slip_bursts=0))
    reference = _end_error(clean, clean)
    blinded = _end_error(blind, clean)
    # 0.0062 m with every panel, 0.0060 blinded; 0.082 blinded with neither the loosening nor
    # the closure's neighbourhood fit, 0.0095 with the loosening alone, 0.0046 with the fit alone
    assert blinded < 1.5 * reference, (blinded, reference)


def _end_error(bag, truth_bag):
    """How far from the truth the lead's last pose is, the first one aligned (default mapping)."""
    with Recording(truth_bag) as rec:
        gt = ground_truth_poses(rec, "lead")
    result = map_recording(bag, MappingConfig())
    truth = associate(np.array([c.stamp for c in result.cycles]), *gt)
    est = [c.poses.T3_world_lead for c in result.cycles]
    aligned = truth[0] @ se3.inverse(est[0]) @ est[-1]
    return float(np.linalg.norm(aligned[:3, 3] - truth[-1][:3, 3]))


def test_the_loop_closure_is_registered_to_the_neighbourhood_too(tmp_path):
    """The hallway loop (seed 0) closed by a pairwise registration 14 mm from the truth against a
    chain of neighbourhood fits, each firmer than it: the closure gives way, and the end is 0.033 m
    off. Registered, like the chain, to the union of the earlier sweep's neighbours (6 mm from the
    truth), it holds: 0.008 m, as near as with pairwise registrations throughout (0.004 m)."""
    bag = tmp_path / "hallway.mcap"
    simulate(validate({"seed": 0, "world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}}), bag)
    assert _end_error(bag, bag) < 0.015


def test_the_weak_floor_loosens_a_fit_along_its_weakest_translation_only():
    """A chain fit's covariance, in a frame turned off the axes, gains the floor's σ² along the
    translation it pins least and nothing elsewhere (the analytic inverse plus a rank-one term);
    a fit given no floor (a loop closure's) keeps its own."""
    from platoon_slam.config import GraphConfig
    from platoon_slam.graph.platoon_graph3d import _chain_floor, _fit_factor
    from platoon_slam.registration.neighbourhood import NeighbourFit

    R = rotations.so3_exp(np.array([0.3, -0.5, 0.9]))
    turned = np.zeros((6, 6))
    turned[:3, :3] = turned[3:, 3:] = R
    covariance = turned @ np.diag([1e-6, 2e-6, 1e-6, 4e-4, 1e-6, 3e-6]) @ turned.T  # 2 cm along R's x
    fit = NeighbourFit(0, np.eye(4), np.linalg.inv(covariance), 100)
    cfg = GraphConfig(neighbour_information_scale=1.0, neighbour_weak_sigma_m=0.05)
    panels = np.zeros(2, bool)  # every step measured by the panel: no gap floor
    loosened = _fit_factor(cfg, fit, 1, _chain_floor(cfg, fit, 1, panels)).noiseModel().noise().covariance()
    expected = covariance.copy()
    expected[3:, 3:] += 0.05**2 * np.outer(R[:, 0], R[:, 0])
    np.testing.assert_allclose(loosened, expected, atol=1e-9)
    assert _chain_floor(cfg.model_copy(update={"neighbour_weak_sigma_m": 0.0}), fit, 1, panels) is None
    np.testing.assert_allclose(_fit_factor(cfg, fit, 1).noiseModel().noise().covariance(), covariance, atol=1e-9)
