"""The gyro between sweeps: bias from the stand-stills, the move's rotation and its σ, against
readings made from a known motion; and in a simulated recording, against ground truth."""

import math

import gtsam
import numpy as np
import pytest

from platoon_slam.config import GraphConfig
from platoon_slam.datasets.gyro import GyroIntegrator, GyroTurn
from platoon_slam.geometry import rotations

DT = 0.1
BIAS = np.radians([0.3, -0.2, 0.25])  # rad/s
NOISE = math.radians(0.1)


def _readings(gyro: GyroIntegrator, rng, t: float, seconds: float, rate: np.ndarray, moving: bool) -> float:
    for _ in range(round(seconds / DT)):
        t += DT
        gyro.add(t, rate + BIAS + rng.normal(0.0, NOISE, 3), moving)
    return t


def test_a_move_between_stand_stills_integrates_to_the_true_rotation_within_its_sigma():
    rng = np.random.default_rng(1)
    rate = np.radians([0.0, 0.5, -8.0])  # a turn on a slope
    errors, sigmas = [], []
    for _ in range(200):
        gyro = GyroIntegrator()
        t = _readings(gyro, rng, 0.0, 20.0, np.zeros(3), False)
        t = _readings(gyro, rng, t, 4.0, rate, True)
        _readings(gyro, rng, t, 10.0, np.zeros(3), False)  # the sweep after the move counts too
        turn = gyro.turn()
        assert turn is not None and turn.samples == 40 and turn.seconds == pytest.approx(4.0)
        errors.append(rotations.so3_log(rotations.so3_exp(rate * 4.0).T @ turn.rotation))
        sigmas.append(turn.sigma)
    errors, sigmas = np.array(errors), np.array(sigmas)
    # analytic: 40 readings' noise over 0.1 s each, and the bias known from 300 readings over 4 s
    expected = NOISE * math.sqrt(40 * DT**2 + 4.0**2 / 300)
    np.testing.assert_allclose(sigmas.mean(axis=0), expected, rtol=0.05)
    np.testing.assert_allclose(errors.std(axis=0), expected, rtol=0.15)
    assert np.all(np.abs(errors.mean(axis=0)) < 3 * expected / math.sqrt(len(errors)))  # the bias is removed


def test_no_turn_without_a_move_a_known_bias_or_every_reading():
    rng = np.random.default_rng(2)
    gyro = GyroIntegrator()
    t = _readings(gyro, rng, 0.0, 20.0, np.zeros(3), False)
    assert gyro.turn() is None  # no move
    fresh = GyroIntegrator()
    t2 = _readings(fresh, rng, 0.0, 1.0, np.zeros(3), False)  # 10 stand-still readings only
    _readings(fresh, rng, t2, 3.0, np.ones(3) * 0.1, True)
    assert fresh.turn() is None
    t = _readings(gyro, rng, t, 1.0, np.ones(3) * 0.1, True)
    gyro.add(t + 2.0, np.ones(3) * 0.1, True)  # two seconds without a reading inside the move
    assert gyro.turn() is None
    t = _readings(gyro, rng, t + 2.0, 1.0, np.ones(3) * 0.1, True)
    gyro.add(t + DT, None, True)  # a message without rates
    assert gyro.turn() is None
    _readings(gyro, rng, t + DT, 1.0, np.ones(3) * 0.1, True)
    assert gyro.turn() is not None  # each move is judged on its own


def test_a_corrupt_reading_is_no_reading():
    rng = np.random.default_rng(4)
    gyro = GyroIntegrator()
    t = _readings(gyro, rng, 0.0, 10.0, np.zeros(3), False)
    gyro.add(t + DT, np.array([np.nan, 0.0, 0.0]), False)  # standing still: left out of the bias
    gyro.add(t + 2 * DT, np.array([1e300, 0.0, 0.0]), False)
    t = _readings(gyro, rng, t + 2 * DT, 10.0, np.zeros(3), False)
    t = _readings(gyro, rng, t, 2.0, np.radians([0.0, 0.0, 10.0]), True)
    turn = gyro.turn()
    assert turn is not None and np.all(np.isfinite(turn.sigma)) and np.all(np.isfinite(turn.rotation))
    assert abs(math.degrees(rotations.so3_log(turn.rotation)[2]) - 20.0) < 0.5
    gyro.add(t + DT, np.array([0.0, np.inf, 0.0]), True)  # inside a move: the move is not known
    assert gyro.turn() is None


def test_the_bias_follows_the_stand_stills_of_the_window_only():
    gyro = GyroIntegrator(window=30.0)
    t = 0.0
    for _ in range(600):  # a minute standing still at one bias, then half a minute at another
        t += DT
        gyro.add(t, np.full(3, 0.01 if t <= 60.0 else 0.02), False)
    for _ in range(300):
        t += DT
        gyro.add(t, np.full(3, 0.02), False)
    gyro.add(t + DT, np.full(3, 0.02), True)
    turn = gyro.turn()
    assert turn is not None
    np.testing.assert_allclose(rotations.so3_log(turn.rotation), 0.0, atol=1e-12)  # the newer bias only


def test_the_gyro_factor_sets_the_relative_rotation_and_leaves_the_translation_free():
    from gtsam.symbol_shorthand import L

    from platoon_slam.graph.platoon_graph3d import _gyro_noise, gyro_sigmas

    cfg = GraphConfig()
    turned = rotations.so3_exp(np.radians([1.0, -0.5, 20.0]))
    turn = GyroTurn(turned, np.radians([0.05, 0.05, 0.06]), 3.0, 30)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose3(L(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    measured = gtsam.Pose3(gtsam.Rot3(turned), np.zeros(3))
    graph.add(gtsam.BetweenFactorPose3(L(0), L(1), measured, _gyro_noise(cfg, turn)))
    values.insert(L(0), gtsam.Pose3())
    values.insert(L(1), gtsam.Pose3(gtsam.Rot3(), np.array([0.8, 0.1, 0.02])))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    pose = result.atPose3(L(1))
    np.testing.assert_allclose(pose.rotation().matrix(), turned, atol=1e-6)
    np.testing.assert_allclose(pose.translation(), [0.8, 0.1, 0.02], atol=1e-9)  # nothing pulled it
    # (a translation held elsewhere, for the marginals)
    hold = gtsam.noiseModel.Diagonal.Precisions(np.array([0.0, 0.0, 0.0, 1e4, 1e4, 1e4]))
    graph.add(gtsam.PriorFactorPose3(L(1), pose, hold))
    # the marginal of the relative rotation: the factor's σ (own, floor, scale factor of 20°)
    sigma = np.sqrt(np.diag(gtsam.Marginals(graph, result).marginalCovariance(L(1)))[:3])
    floor, scale = math.radians(cfg.gyro.sigma_floor_deg), cfg.gyro.scale_sigma * turn.angle
    np.testing.assert_allclose(sigma, np.sqrt(turn.sigma**2 + floor**2 + scale**2), rtol=1e-3)
    np.testing.assert_allclose(gyro_sigmas(cfg, turn), sigma, rtol=1e-3)


def test_a_simulated_run_gives_each_robot_its_turn_within_its_sigma(tmp_path):
    from platoon_slam.config import validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.simulation.run import simulate

    bag = tmp_path / "tube.mcap"
    simulate(validate({"seed": 2, "world": {"type": "lava-tube", "length": 20.0}}), bag)
    with Recording(bag) as rec:
        cycles = list(read_cycles(rec))
        for robot in ("lead", "follower"):
            truth = associate(np.array([c.stamp for c in cycles]), *ground_truth_poses(rec, robot))
            assert robot not in cycles[0].gyro_turns  # no move before the first sweep
            z = []
            for t in range(1, len(cycles)):
                turn = cycles[t].gyro_turns[robot]
                error = rotations.so3_log((truth[t - 1][:3, :3].T @ truth[t][:3, :3]).T @ turn.rotation)
                z.append(error / turn.sigma)
            z = np.array(z)
            assert len(z) >= 15
            assert np.mean(np.abs(z) < 3.0) > 0.95  # its σ is honest
            assert 0.6 < np.std(z) < 1.4
