"""The heading budget against steps whose errors are known by construction."""

import math

import numpy as np
import pytest

from platoon_slam.config import MappingConfig
from platoon_slam.datasets.gyro import GyroTurn
from platoon_slam.evaluation.heading_budget import heading_errors
from platoon_slam.geometry import se2, se3
from platoon_slam.mapper import CycleEstimate, CycleMeasurements, CyclePoses, MappingResult
from platoon_slam.registration.icp3d import Registration3D

BEHIND = se2.from_xytheta(-1.0, 0.1, 0.05)  # the follower, seen from its lead
INFORMATION = np.diag([4e8, 4e8, 1e8, 1e6, 1e6, 1e6])  # a registration's: [rotation, translation]
# Constant panel sigmas (no error model): 0.5° per measurement.
CONFIG = MappingConfig.model_validate({"graph": {"panel": {"error_model": None, "sigma_deg": 0.5}}})
GYRO_SIGMA = 0.001  # rad, the turn's own σ


def _pose(k: int, extra_yaw: float = 0.0) -> np.ndarray:
    """A winding, climbing, rolling path: a different turn every step."""
    return se3.from_xyz_rpy(0.85 * k, 0.3 * math.sin(k), 0.02 * k, 0.01, 0.03, 0.2 * math.sin(0.7 * k) + extra_yaw)


def _rotvec(T: np.ndarray) -> np.ndarray:
    from platoon_slam.geometry import rotations

    return rotations.so3_log(T[:3, :3])


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _result(
    n: int, panel: float, registration: float, solution: float, gyro: float = 0.0
) -> tuple[MappingResult, np.ndarray]:
    """Cycles whose step-1 panel turns each lead step ``panel`` (rad) too far, whose 3D
    registration ``registration``, whose gyro ``gyro`` and whose solution ``solution``; and the
    true poses."""
    truth = np.array([_pose(k) for k in range(n)])
    cycles = []
    for t in range(n):
        m = CycleMeasurements(T_F_L_2=se2.inverse(BEHIND))
        if t:
            # Seen from where the follower stood: the lead's step, in the levelled frame.
            dx, dy = (se3.inverse(truth[t - 1]) @ truth[t])[:2, 3]
            step = se2.from_xytheta(dx, dy, _yaw(truth[t]) - _yaw(truth[t - 1]) + panel)
            m.T_F_L_1 = se2.inverse(BEHIND) @ step
            reg = se3.inverse(truth[t - 1]) @ _pose(t, registration)
            m.reg3d, m.reg3d_used = Registration3D(reg, True, 5, 0.01, 500, 0.9, INFORMATION), t % 3 != 0
            turned = (se3.inverse(truth[t - 1]) @ _pose(t, gyro))[:3, :3]
            m.gyro_turns = {"lead": GyroTurn(turned, np.full(3, GYRO_SIGMA), 3.0, 30)}
        poses = CyclePoses(np.eye(3), np.eye(3), 0.0)
        poses.set3(_pose(t, t * solution), _pose(t, t * solution))
        cycles.append(CycleEstimate(t, float(t), poses, m))
    return MappingResult(CONFIG, cycles), truth


def test_each_source_gets_the_error_it_was_given():
    result, truth = _result(12, 0.002, -0.001, 0.0005, gyro=0.0007)
    errors = heading_errors(result, truth)
    np.testing.assert_allclose(errors["panels"].errors, 0.002, atol=1e-12)
    np.testing.assert_allclose(errors["gyro"].errors, 0.0007, atol=1e-12)
    np.testing.assert_allclose(errors["registration 3D"].errors, -0.001, atol=1e-12)
    np.testing.assert_allclose(errors["solution"].errors, 0.0005, atol=1e-12)
    assert "slice ICP" not in errors  # no step had one
    assert list(errors["registration 3D"].steps) == [t for t in range(1, 12) if t % 3]  # the used ones
    summary = errors["panels"].summary()
    assert summary["steps"] == 11 and summary["mean_deg"] == pytest.approx(math.degrees(0.002))
    assert summary["sum_deg"] == pytest.approx(11 * math.degrees(0.002))
    # The σ the graph assumes: two panels of 0.5° make a step; the registration's deflated information.
    assert summary["assumed_sigma_deg"] == pytest.approx(math.hypot(0.5, 0.5))
    scale = CONFIG.graph.registration_information_scale
    assumed = errors["registration 3D"].summary()["assumed_sigma_deg"]
    assert assumed == pytest.approx(math.degrees(1 / math.sqrt(scale * 1e8)))
    assert errors["solution"].summary()["assumed_sigma_deg"] is None
    # the gyro's: its own σ, the floor, the scale factor's share of each step's turn
    gyro = CONFIG.graph.gyro
    angles = np.array([np.linalg.norm(_rotvec(se3.inverse(truth[t - 1]) @ _pose(t, 0.0007))) for t in range(1, 12)])
    floor = math.radians(gyro.sigma_floor_deg)
    expected = np.sqrt(np.mean(GYRO_SIGMA**2 + floor**2 + (gyro.scale_sigma * angles) ** 2))
    assert errors["gyro"].summary()["assumed_sigma_deg"] == pytest.approx(math.degrees(expected))


def test_exact_measurements_have_no_error_and_the_turns_are_the_true_ones():
    result, truth = _result(8, 0.0, 0.0, 0.0)
    errors = heading_errors(result, truth)
    for e in errors.values():
        np.testing.assert_allclose(e.errors, 0.0, atol=1e-12)
    turns = [0.2 * (math.sin(0.7 * t) - math.sin(0.7 * (t - 1))) for t in range(1, 8)]
    np.testing.assert_allclose(errors["panels"].true_turns, turns, atol=1e-12)


def test_a_random_walk_is_told_from_a_bias():
    rng = np.random.default_rng(3)
    result, truth = _result(400, 0.0, 0.0, 0.0)
    walk = np.concatenate([[0.0], np.cumsum(rng.normal(0.0, 0.001, len(truth) - 1))])
    for t, c in enumerate(result.cycles):  # the solution's heading off by the walk's sum so far
        c.poses.set3(_pose(t, walk[t]), _pose(t, walk[t]))
    summary = heading_errors(result, truth)["solution"].summary()
    assert summary["sigma_deg"] == pytest.approx(math.degrees(0.001), rel=0.1)
    assert abs(summary["lag1"]) < 0.15 and abs(summary["mean_deg"]) < math.degrees(0.0002)
    assert summary["sum_deg"] == pytest.approx(math.degrees(walk[-1]))
