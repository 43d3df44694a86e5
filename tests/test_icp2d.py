"""2D ICP against known transforms (small_gicp-style tests: perturbed starts, swapped inputs)."""

import math

import numpy as np
import pytest

from platoon_slam.geometry import se2
from platoon_slam.registration.icp2d import icp2d


def _room(rng, n=1500):
    """An irregular closed outline (a cave section seen from above), with noise."""
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = 3.0 + 0.6 * np.sin(3 * t) + 0.25 * np.cos(7 * t + 1) + 0.08 * np.sin(23 * t)
    pts = np.column_stack([1.5 * r * np.cos(t), r * np.sin(t)])
    return pts + 0.003 * rng.standard_normal(pts.shape)


def _err(T_est, T_true):
    d = se2.to_xytheta(se2.inverse(T_true) @ T_est)
    return math.hypot(d[0], d[1]), abs(d[2])


@pytest.mark.parametrize("seed", range(4))
def test_recovers_known_transform_from_perturbed_starts(seed):
    rng = np.random.default_rng(seed)
    target = _room(rng)
    T_true = se2.from_xytheta(0.6, -0.3, math.radians(12))
    source = se2.transform_points(se2.inverse(T_true), _room(rng))  # an independent sampling
    for _ in range(5):
        init = T_true @ se2.from_xytheta(*(rng.normal(size=3) * [0.15, 0.15, math.radians(5)]))
        res = icp2d(source, target, init)
        assert res.converged
        dt, dr = _err(res.T, T_true)
        assert dt < 0.01 and dr < math.radians(0.3)
        assert res.fitness > 0.9 and res.rmse < 0.01


def test_swapped_inputs_give_the_inverse():
    rng = np.random.default_rng(7)
    a = _room(rng)
    T_true = se2.from_xytheta(-0.4, 0.2, math.radians(-8))
    b = se2.transform_points(se2.inverse(T_true), _room(rng))
    forward = icp2d(b, a, np.eye(3))
    backward = icp2d(a, b, np.eye(3))
    dt, dr = _err(forward.T @ backward.T, np.eye(3))
    assert dt < 0.01 and dr < math.radians(0.3)


def test_corridor_information_shows_the_weak_axis():
    # Two long straight walls along x: ICP cannot tell where along x it is.
    rng = np.random.default_rng(3)
    x = rng.uniform(-4, 4, 800)
    walls = np.column_stack([x, np.where(rng.random(800) < 0.5, 1.0, -1.0)])
    walls += 0.003 * rng.standard_normal(walls.shape)
    res = icp2d(walls + [0.05, 0.0], walls, np.eye(3))
    vals, vecs = np.linalg.eigh(res.information)
    weak = vecs[:, 0]
    assert abs(weak[0]) > 0.99  # the weakest direction is translation along the corridor
    assert vals[0] < 1e-2 * vals[1]  # two orders of magnitude weaker than across it


def test_too_few_points_is_reported_not_forced():
    res = icp2d(np.zeros((5, 2)), np.zeros((5, 2)), np.eye(3))
    assert not res.converged and res.inliers == 0
