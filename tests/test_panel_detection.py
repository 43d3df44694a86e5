"""Panel detection and the relative pose on synthetic scans with a known panel pose."""

import math

import numpy as np
import pytest

from platoon_slam.config import PanelDetectorConfig
from platoon_slam.geometry import se2
from platoon_slam.platoon import panel as panel_mod
from platoon_slam.platoon.measurement import paper_quantities, relative_pose
from platoon_slam.platoon.panel import detect

ANGLES = (np.arange(683) - 341) * 2 * np.pi / 1024
CFG = PanelDetectorConfig()


def _cast(segments, sigma=0.0, rng=None):
    """Ranges from the origin to the nearest of 2D segments [(p0, p1), ...]; inf for none."""
    d = np.column_stack([np.cos(ANGLES), np.sin(ANGLES)])
    best = np.full(len(ANGLES), np.inf)
    for p0, p1 in segments:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        e = p1 - p0
        denom = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (p0[0] * (-e[1]) - p0[1] * (-e[0])) / denom
            u = (d[:, 0] * p0[1] - d[:, 1] * p0[0]) / denom
        ok = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(ok & (t < best), t, best)
    if sigma and rng is not None:
        finite = np.isfinite(best)
        best[finite] += sigma * rng.standard_normal(finite.sum())
    best[best > 4.0] = np.inf
    return best


def _panel_segment(centre, heading, width=0.40):
    """The face of a panel whose normal (pointing away from the laser) has angle ``heading``."""
    along = np.array([-math.sin(heading), math.cos(heading)])
    return centre - along * width / 2, centre + along * width / 2


CASES = [(r, b, h) for r in (0.5, 1.5, 2.5, 3.6) for b in (-25.0, 0.0, 30.0) for h in (-60.0, -30.0, 0.0, 45.0, 60.0)]


@pytest.mark.parametrize("rng_, bearing, heading", CASES)
def test_panel_found_with_clutter_and_walls(rng_, bearing, heading):
    rng = np.random.default_rng(int(rng_ * 100 + bearing * 7 + heading + 1000))
    centre = rng_ * np.array([math.cos(math.radians(bearing)), math.sin(math.radians(bearing))])
    face = _panel_segment(centre, math.radians(bearing + heading))
    clutter = [
        ((1.0, -1.6), (1.2, -1.5)),
        ((0.3, 1.2), (0.45, 1.25)),  # rocks
        ((-3, 2.3), (6, 2.3)),
        ((-3, -2.3), (6, -2.3)),  # corridor walls at the panel's ranges
        ((4.5, -2.0), (4.5, 1.9)),
    ]
    ranges = _cast([face] + clutter, sigma=0.003, rng=rng)
    obs = detect(ranges, ANGLES, 0.40, CFG)
    assert obs is not None
    assert np.linalg.norm(obs.centre - centre) < 0.03
    phi = math.atan2(obs.normal[1], obs.normal[0])
    assert abs(se2.wrap_angle(phi - math.radians(bearing + heading))) < math.radians(4.0)


def test_flat_wall_piece_of_panel_width_is_refused_by_the_prior():
    # A wall segment as wide as the panel, off to the side, with the real panel ahead.
    decoy = ((1.0, 1.6), (1.4, 1.6))
    face = _panel_segment(np.array([1.5, 0.0]), 0.0)
    ranges = _cast([face, decoy, ((-3, -2.5), (6, -2.5))])
    obs = detect(ranges, ANGLES, 0.40, CFG, predicted=np.array([1.5, 0.05]))
    assert abs(obs.centre[0] - 1.5) < 0.02 and abs(obs.centre[1]) < 0.02
    # Without the panel, the decoy is refused by the gate around the prediction.
    assert detect(_cast([decoy]), ANGLES, 0.40, CFG, predicted=np.array([1.5, 0.0])) is None


def test_no_panel_is_reported_not_zero():
    ranges = _cast([((-3, 1.9), (6, 1.9)), ((-3, -2.0), (6, -2.0)), ((3.0, -2), (3.0, 2))])
    assert detect(ranges, ANGLES, 0.40, CFG) is None
    assert detect(np.full(683, np.inf), ANGLES, 0.40, CFG) is None
    assert detect(np.full(683, np.nan), ANGLES, 0.40, CFG) is None


def test_partial_occlusion_keeps_the_centre():
    centre = np.array([2.0, 0.0])
    face = _panel_segment(centre, 0.0)
    post = ((1.2, 0.05), (1.2, 0.25))  # covers the panel's left part
    obs = detect(_cast([face, post]), ANGLES, 0.40, CFG)
    assert obs is not None and obs.occluded
    assert obs.width < 0.35
    assert np.linalg.norm(obs.centre - centre) < 0.03


def test_fit_line_is_right_at_any_slope():
    for angle in np.radians([0, 30, 89.9, 90, 135]):
        t = np.linspace(-0.2, 0.2, 30)
        pts = np.column_stack([1 + t * math.cos(angle), 0.5 + t * math.sin(angle)])
        _, direction, rms = panel_mod.fit_line(pts)
        assert abs(abs(direction @ [math.cos(angle), math.sin(angle)]) - 1) < 1e-12 and rms < 1e-12


def test_relative_pose_and_paper_quantities():
    # Lead 1.8 m ahead, 0.3 m left, turned 20 degrees; laser 0.12 m ahead of the follower's
    # base, panel 0.34 m behind the lead's.
    T_F_L = se2.from_xytheta(1.8, 0.3, math.radians(20))
    T_base_laser = se2.from_xytheta(0.12, 0.0, 0.0)
    T_base_panel = se2.from_xytheta(-0.34, 0.0, 0.0)
    T_laser_face = se2.inverse(T_base_laser) @ T_F_L @ T_base_panel @ se2.from_xytheta(-0.005, 0, 0)
    x, y, th = se2.to_xytheta(T_laser_face)
    face = _panel_segment(np.array([x, y]), th)
    obs = detect(_cast([face]), ANGLES, 0.40, CFG)
    est = relative_pose(obs, T_base_laser, T_base_panel)
    np.testing.assert_allclose(se2.to_xytheta(est), [1.8, 0.3, math.radians(20)], atol=2e-3)
    assert paper_quantities(obs).phi == pytest.approx(math.radians(20), abs=1e-3)


def test_paper_quantities_of_a_panel_facing_the_laser():
    # Seen square-on, the beams sample the face evenly and its mean is its centre.
    bearing = math.radians(12)
    centre = 1.7 * np.array([math.cos(bearing), math.sin(bearing)])
    obs = detect(_cast([_panel_segment(centre, bearing)]), ANGLES, 0.40, CFG)
    m = paper_quantities(obs)
    assert m.rho == pytest.approx(1.7, abs=2e-3)
    half_beam = 0.5 * 2 * math.pi / 1024  # the beams that fall on the face are discrete
    assert m.alpha == pytest.approx(bearing + math.pi / 2, abs=half_beam)  # the paper's pi/2 = ahead
    assert m.phi == pytest.approx(bearing, abs=1e-3)


@pytest.mark.parametrize("heading", [-30.0, 0.0, 30.0])
def test_panel_found_near_the_end_of_the_range(heading):
    centre = np.array([3.85, 0.1])
    bearing = math.atan2(centre[1], centre[0])
    face = _panel_segment(centre, bearing + math.radians(heading))
    obs = detect(_cast([face, ((-3, 2.3), (6, 2.3))], sigma=0.004, rng=np.random.default_rng(1)), ANGLES, 0.40, CFG)
    assert obs is not None and np.linalg.norm(obs.centre - centre) < 0.04
