"""Eqs. (1)-(4) of the paper: the exact SE(2) updates against the printed equations."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from platoon_slam.geometry import se2
from platoon_slam.platoon.estimator import (
    paper_eq2,
    paper_eq4,
    paper_eq4_corrected,
    step1_lead,
    step2_follower,
)
from platoon_slam.platoon.measurement import PaperMeasurement


def _measurement_of(T_rel: np.ndarray) -> PaperMeasurement:
    """What the follower measures of a robot at T_rel, panel and laser at the origins."""
    x, y, th = se2.to_xytheta(T_rel)
    return PaperMeasurement(math.hypot(x, y), math.atan2(y, x) + math.pi / 2, th)


def test_eq2_by_hand():
    # Follower at (1, 2) facing +y; lead seen 2 m straight ahead, turned 10 degrees left.
    m = PaperMeasurement(rho=2.0, alpha=math.pi / 2, phi=math.radians(10))
    np.testing.assert_allclose(
        paper_eq2(np.array([1.0, 2.0, math.pi / 2]), m), [1.0, 4.0, math.pi / 2 + math.radians(10)], atol=1e-12
    )
    # Seen 1 m away at 90 degrees to the left (alpha = pi): beta = pi + pi/2 - pi/2.
    m = PaperMeasurement(rho=1.0, alpha=math.pi, phi=0.0)
    np.testing.assert_allclose(paper_eq2(np.array([1.0, 2.0, math.pi / 2]), m)[:2], [0.0, 2.0], atol=1e-12)


pose = st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-3.1, 3.1))
rel = st.tuples(st.floats(0.5, 2.5), st.floats(-0.8, 0.8), st.floats(-0.5, 0.5))


@given(pose, rel)
def test_step1_equals_printed_eq2(follower, relative):
    T_F_L = se2.from_xytheta(*relative)
    exact = se2.to_xytheta(step1_lead(se2.from_xytheta(*follower), T_F_L))
    printed = paper_eq2(np.array(follower), _measurement_of(T_F_L))
    np.testing.assert_allclose(exact[:2], printed[:2], atol=1e-9)
    assert abs(se2.wrap_angle(exact[2] - printed[2])) < 1e-9


@given(pose, rel)
def test_step2_equals_corrected_eq4(lead, relative):
    T_F_L = se2.from_xytheta(*relative)
    exact = se2.to_xytheta(step2_follower(se2.from_xytheta(*lead), T_F_L))
    corrected = paper_eq4_corrected(np.array(lead), _measurement_of(T_F_L))
    np.testing.assert_allclose(exact[:2], corrected[:2], atol=1e-9)
    assert abs(se2.wrap_angle(exact[2] - corrected[2])) < 1e-9


@given(pose, st.floats(0.5, 2.5), st.floats(-0.8, 0.8))
def test_printed_eq4_is_right_when_the_robots_are_parallel(lead, x, y):
    T_F_L = se2.from_xytheta(x, y, 0.0)  # phi' = 0: theta_L equals the follower's heading
    exact = se2.to_xytheta(step2_follower(se2.from_xytheta(*lead), T_F_L))
    np.testing.assert_allclose(exact[:2], paper_eq4(np.array(lead), _measurement_of(T_F_L))[:2], atol=1e-9)


def test_printed_eq4_is_wrong_when_headings_differ():
    # Lead at the origin facing +x; follower 1.5 m behind, turned 20 degrees.
    T_F_L = se2.inverse(se2.from_xytheta(-1.5, 0.0, math.radians(20)))
    m = _measurement_of(T_F_L)
    exact = se2.to_xytheta(step2_follower(np.eye(3), T_F_L))
    np.testing.assert_allclose(exact, [-1.5, 0.0, math.radians(20)], atol=1e-12)
    printed = paper_eq4(np.zeros(3), m)
    # The printed bearing uses theta_L: the follower lands off by rho * phi' sideways.
    assert np.linalg.norm(printed[:2] - exact[:2]) == pytest.approx(2 * 1.5 * math.sin(math.radians(10)), abs=1e-9)
