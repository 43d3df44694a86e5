"""The 6-DoF platoon graph: Pose3 variables, 3D registration, IMU attitude with its bias."""

import math

import gtsam
import numpy as np
import pytest

from platoon_slam.config import GraphConfig, OdometryFactorConfig
from platoon_slam.geometry import rotations, se3
from platoon_slam.graph import platoon_graph3d as g3
from platoon_slam.mapper import CycleEstimate, CycleMeasurements, CyclePoses
from platoon_slam.geometry.se3 import planar
from platoon_slam.registration.icp3d import Registration3D


def _numerical_jacobian(f, x, retract, dim, eps=1e-6):
    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = eps
        cols.append((f(retract(x, d)) - f(retract(x, -d))) / (2 * eps))
    return np.column_stack(cols)


def test_attitude_factor_error_and_jacobians():
    pose = gtsam.Pose3(se3.from_xyz_rpy(1.0, 2.0, 0.5, 0.1, -0.2, 0.7))
    bias = gtsam.Rot3(rotations.from_rpy(0.01, -0.02, 0.0))
    roll_pitch = (0.12, -0.15)
    factor = g3._attitude(1, 2, roll_pitch, 0.01)
    values = gtsam.Values()
    values.insert(1, pose)
    values.insert(2, bias)

    def error(p, b):
        v = gtsam.Values()
        v.insert(1, p)
        v.insert(2, b)
        return factor.unwhitenedError(v)

    # Zero exactly when the body turned by the bias has the measured roll and pitch.
    truth = gtsam.Pose3(gtsam.Rot3(rotations.from_rpy(*roll_pitch, 0.3) @ bias.matrix().T), np.zeros(3))
    np.testing.assert_allclose(error(truth, bias), 0.0, atol=1e-12)
    jacobians = factor.linearize(values).jacobian()[0]  # whitened: undo the 1/sigma
    J_pose = _numerical_jacobian(lambda p: error(p, bias), pose, lambda p, d: p.retract(d), 6)
    J_bias = _numerical_jacobian(lambda b: error(pose, b), bias, lambda b, d: b.retract(d), 3)
    np.testing.assert_allclose(jacobians * 0.01, np.hstack([J_pose, J_bias]), atol=1e-6)


def _path(turns: bool, n=24, step=0.9):
    """Flat lead poses: a square loop (heading along each side) or a straight line."""
    poses = [se3.from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
    for t in range(1, n):
        yaw = (t // (n // 4)) * math.pi / 2 if turns else 0.0
        x, y = poses[-1][:2, 3] + step * np.array([math.cos(yaw), math.sin(yaw)])
        poses.append(se3.from_xyz_rpy(x, y, 0.0, 0.0, 0.0, yaw))
    return poses


def _cycles(poses, imu_bias_pitch, rng):
    """Exact relative 3D registrations; IMU readings with a constant pitch bias and noise;
    initial values dead-reckoned from the biased IMU (nose up, so climbing)."""
    out = []
    for t, T in enumerate(poses):
        rp = (rng.normal(0, math.radians(0.05)), imu_bias_pitch + rng.normal(0, math.radians(0.05)))
        reg = None
        if t:
            reg = Registration3D(
                se3.inverse(poses[t - 1]) @ T, True, 5, 0.005, 1000, 0.9, np.diag([4e6] * 3 + [1e6] * 3)
            )
        planar_poses = CyclePoses(planar(T), planar(T @ se3.from_xyz_rpy(-1.0, 0, 0, 0, 0, 0)), 0.0)
        c = CycleEstimate(t, float(t), planar_poses, CycleMeasurements(roll_pitch=rp, reg3d=reg, reg3d_used=t > 0))
        guess = T.copy()
        guess[2, 3] = -0.9 * t * math.sin(imu_bias_pitch)  # nose-down positive: a negative bias climbs
        c.poses.set3(guess @ se3.from_xyz_rpy(0, 0, 0, *rp, 0), guess @ se3.from_xyz_rpy(-1.0, 0, 0, 0, 0, 0))
        out.append(c)
    return out


@pytest.mark.parametrize("turns", [False, True])
def test_imu_pitch_bias_is_estimated_where_the_heading_turns(turns):
    rng = np.random.default_rng(0)
    poses = _path(turns)
    bias = math.radians(-1.0)  # the IMU reads 1 degree nose-up on level ground
    graph, values = g3.build_graph(_cycles(poses, bias, rng), GraphConfig(registration_information_scale=1.0))
    result = g3.optimize(graph, values)
    z_end = result.atPose3(g3.L(len(poses) - 1)).translation()[2]
    estimated_bias = rotations.to_rpy(result.atRot3(g3.BIAS["lead"]).matrix())[1]
    if turns:
        # A body-fixed bias turns with the robot while a true slope does not: around the loop
        # the registrations tell them apart, the bias is found and the height stays level.
        assert estimated_bias == pytest.approx(bias, abs=math.radians(0.1))
        assert abs(z_end) < 0.02
    else:
        # Straight ahead the two are the same reading: the map climbs by bias x distance,
        # which no estimator can undo without another reference for gravity.
        distance = 0.9 * (len(poses) - 1)
        assert abs(z_end) == pytest.approx(distance * math.sin(abs(bias)), rel=0.3)


def test_a_sloping_tube_in_6dof_where_the_planar_mode_cannot(tmp_path):
    """Issue 4: a tube whose floor pitches 10-20 degrees. The 6-DoF graph keeps the height;
    the planar mode, even with its IMU-pitch height, drifts in height and along the tube."""
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.evaluation import metrics
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.datasets import Recording
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate

    bag = tmp_path / "slope.mcap"
    world = {"type": "lava-tube", "length": 40.0, "slope_deg": 12.0, "floor_elevation_change": 1.0}
    simulate(validate({"seed": 2, "world": world}), bag)
    errors = {}
    for name, cfg in {
        "6-DoF": {"method": "graph"},
        "planar": {"method": "platoon-icp", "vertical": "imu-pitch"},
    }.items():
        result = map_recording(bag, MappingConfig.model_validate(cfg))
        stamps, est = result.trajectory("lead")
        with Recording(bag) as rec:
            gt = associate(stamps * 1e-9, *ground_truth_poses(rec, "lead"))
        assert gt[-1][2, 3] - gt[0][2, 3] > 6.0  # it really climbs
        errors[name] = (np.abs(metrics.vertical_errors(est, gt)).max(), metrics.end_error(est, gt))
    assert errors["6-DoF"][0] < 0.15 and errors["6-DoF"][1] < 0.3
    assert errors["planar"][0] > 2 * errors["6-DoF"][0] and errors["planar"][1] > 2 * errors["6-DoF"][1]


def test_odometry_and_gyro_factors_bridge_a_cycle_without_panel_or_registration():
    """Optional weak factors: where neither panel nor registration links two cycles, the wheel
    distance and the gyro's turn carry the pose across (instead of the loose fallback alone)."""
    rng = np.random.default_rng(0)
    poses = _path(False, n=8)
    cycles = _cycles(poses, 0.0, rng)
    for t, c in enumerate(cycles[1:], start=1):
        true_step = planar(se3.inverse(poses[t - 1]) @ poses[t])
        c.measured.dead_reckoned = {"lead": true_step @ se2_step(0.02, 0.0, 0.0)}  # 2 cm wheel error
    gap = cycles[4]
    gap.measured.reg3d_used, gap.measured.T_F_L_1 = False, None
    gap.poses.set3(gap.poses.T3_world_lead @ se3.from_xyz_rpy(0.4, 0.3, 0, 0, 0, 0.1), gap.poses.T3_world_follower)
    ends = {}
    for on in (False, True):
        graph, values = g3.build_graph(
            cycles, GraphConfig(odometry=OdometryFactorConfig(enabled=on), registration_information_scale=1.0)
        )
        result = g3.optimize(graph, values)
        ends[on] = np.linalg.norm(result.atPose3(g3.L(7)).translation() - poses[7][:3, 3])
    # The loose fallback still pulls toward the bad guess, but the gyro fixes the heading and
    # the wheels most of the step.
    assert ends[True] < 0.4 * ends[False]


def se2_step(x, y, th):
    from platoon_slam.geometry import se2

    return se2.from_xytheta(x, y, th)


def test_ground_contact_zero_on_an_arc_and_jacobians_match():
    # Two poses on a vertical circular arc (a floor curving up by 4 degrees over the step),
    # heading along it and pitched with it: the chord is perpendicular to the mean normal.
    r = 12.0
    poses = []
    for a in (0.0, math.radians(4.0)):
        x, z = r * math.sin(a), r * (1.0 - math.cos(a))
        poses.append(gtsam.Pose3(se3.from_xyz_rpy(x, 0.0, z, 0.0, -a, 0.0)))  # nose up: negative pitch
    factor = g3._ground_contact(1, 2, 0.02)

    def error(p1, p2):
        v = gtsam.Values()
        v.insert(1, p1)
        v.insert(2, p2)
        return factor.unwhitenedError(v)

    np.testing.assert_allclose(error(*poses), 0.0, atol=1e-12)
    # Lifting the second pose by 5 cm is an error of about 5 cm.
    lifted = gtsam.Pose3(poses[1].rotation(), poses[1].translation() + np.array([0.0, 0.0, 0.05]))
    assert error(poses[0], lifted)[0] == pytest.approx(0.05, abs=1e-3)
    # Analytic Jacobians against numerical ones at a generic pair.
    p1 = gtsam.Pose3(se3.from_xyz_rpy(1.0, 2.0, 0.3, 0.1, -0.2, 0.7))
    p2 = gtsam.Pose3(se3.from_xyz_rpy(1.8, 2.4, 0.1, -0.05, 0.15, 0.9))
    values = gtsam.Values()
    values.insert(1, p1)
    values.insert(2, p2)
    jacobians = factor.linearize(values).jacobian()[0] * 0.02  # whitened: undo the 1/sigma
    J1 = _numerical_jacobian(lambda p: error(p, p2), p1, lambda p, d: p.retract(d), 6)
    J2 = _numerical_jacobian(lambda p: error(p1, p), p2, lambda p, d: p.retract(d), 6)
    np.testing.assert_allclose(jacobians, np.hstack([J1, J2]), atol=1e-6)


def test_loop_closure_takes_the_plane_from_the_slices_and_the_rest_from_the_sweeps():
    from platoon_slam.geometry import se2
    from platoon_slam.registration.icp2d import ICPResult

    pose_s = se3.from_xyz_rpy(2.0, 1.0, 0.3, 0.02, -0.03, 0.4)
    pose_t = se3.from_xyz_rpy(2.6, 1.2, 0.35, -0.01, 0.04, 0.5)
    truth = se3.inverse(pose_s) @ pose_t
    heading = lambda p: se3.from_xyz_rpy(*p[:3, 3], 0.0, 0.0, rotations.to_rpy(p[:3, :3])[2])  # noqa: E731
    between_headings = se3.inverse(heading(pose_s)) @ heading(pose_t)
    tilt = lambda p: se3.inverse(heading(p)) @ p  # noqa: E731
    # The sweeps slid 7 cm along x and turned 0.5 degrees about the vertical; the slices are
    # exact in the plane.
    slid = between_headings @ se3.from_xyz_rpy(0.07, 0.0, 0.0, 0.0, 0.0, math.radians(0.5))
    sweeps_T = se3.inverse(tilt(pose_s)) @ slid @ tilt(pose_t)
    slice_T = planar(between_headings)
    info3, info2 = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 1e4, np.diag([7.0, 8.0, 9.0]) * 1e4
    sweeps = Registration3D(sweeps_T, True, 10, 0.01, 1000, 0.8, info3)
    slices = ICPResult(slice_T, True, 10, 0.005, 300, 0.9, info2)
    T, information = g3._slices_and_sweeps(sweeps, slices, pose_s, pose_t)
    np.testing.assert_allclose(T, truth, atol=1e-9)  # the slide and the turn are gone
    # Roll, pitch, height keep the sweeps' information; x, y, heading take the slices'.
    np.testing.assert_allclose(np.diag(information), [1e4, 2e4, 9e4, 7e4, 8e4, 6e4])
    assert se2.to_xytheta(slice_T)[0] > 0.5  # a real step, not a trivial case


def test_the_end_covariance_and_the_search_marginals_are_gtsams_where_cholesky_copes():
    """By QR (a 1 km run defeats Cholesky): the end covariance with the end pose last, the loop
    search's marginals with a weak prior on every pose; the same numbers as GTSAM's Marginals
    of the same graph on a chain it can factor."""
    from gtsam.symbol_shorthand import L

    from platoon_slam.graph.platoon_graph import _weak_prior, end_covariance, marginals

    rng = np.random.default_rng(0)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(
        gtsam.PriorFactorPose3(L(0), gtsam.Pose3(), gtsam.noiseModel.Diagonal.Sigmas(np.r_[[1e-3] * 3, [1e-2] * 3]))
    )
    values.insert(L(0), gtsam.Pose3())
    for k in range(1, 30):
        step = gtsam.Pose3(gtsam.Rot3.Ypr(*rng.normal(0, 0.05, 3)), rng.normal(0, 1, 3))
        noise = gtsam.noiseModel.Diagonal.Sigmas(rng.uniform(0.01, 0.1, 6))
        graph.add(gtsam.BetweenFactorPose3(L(k - 1), L(k), step, noise))
        values.insert(L(k), values.atPose3(L(k - 1)).compose(step))
    expected = gtsam.Marginals(graph, values).marginalCovariance(L(29))
    np.testing.assert_allclose(end_covariance(graph, values, L(29)), expected, rtol=1e-8, atol=1e-12)
    regularised = gtsam.NonlinearFactorGraph(graph)
    for key in values.keys():
        regularised.add(_weak_prior(values, key, 100.0))
    ours, reference = marginals(graph, values), gtsam.Marginals(regularised, values)
    for k in (0, 14, 29):
        np.testing.assert_allclose(
            ours.marginalCovariance(L(k)), reference.marginalCovariance(L(k)), rtol=1e-8, atol=1e-12
        )
    # the weak priors barely change it
    np.testing.assert_allclose(ours.marginalCovariance(L(29)), expected, atol=0.01 * np.abs(expected).max())
