"""The fused platoon graph: panel and ICP weighed by their uncertainty (beyond the paper)."""

import math

import numpy as np

from platoon_slam.config import GraphConfig
from platoon_slam.geometry import se2
from platoon_slam.graph.platoon_graph import optimize_cycles
from platoon_slam.pipeline import CycleEstimate
from platoon_slam.registration.icp2d import ICPResult


def _straight_run(n=12, step=0.9, gap=1.0):
    lead = [se2.from_xytheta(step * t, 0.0, 0.0) for t in range(n)]
    follower = [se2.from_xytheta(step * t - gap, 0.0, 0.0) for t in range(n)]
    return lead, follower


def _cycles(lead, follower, icp_T, icp_info, start_error):
    cycles = []
    for t in range(len(lead)):
        m1 = se2.inverse(follower[t - 1]) @ lead[t] if t else None
        m2 = se2.inverse(follower[t]) @ lead[t]
        T = icp_T(t) if callable(icp_T) else icp_T
        icp = ICPResult(T, True, 5, 0.003, 500, 0.95, icp_info) if t else None
        # The initial values are off: the graph has to find the poses from its factors.
        guess = se2.from_xytheta(*(se2.to_xytheta(lead[t]) + (start_error * t if t else 0)))
        cycles.append(CycleEstimate(t, float(t), guess, guess @ se2.inverse(m2), 0.0, m1, m2, icp, t > 0, 0.0))
    return cycles


def test_along_a_straight_tube_the_panel_decides_and_across_icp_helps():
    lead, follower = _straight_run()
    # ICP in a straight tube: wrong along the axis (0.7 instead of 0.9 m) but sure of y and
    # heading; its information says so (weak along x).
    icp_T = se2.from_xytheta(0.7, 0.0, 0.0)
    info = np.diag([1e-2, 1e6, 1e7])
    cycles = _cycles(lead, follower, icp_T, info, start_error=np.array([0.05, 0.03, 0.01]))
    optimize_cycles(cycles, GraphConfig(panel_sigma_m=0.01, panel_sigma_deg=0.5, icp_information_scale=1.0))
    end = se2.to_xytheta(cycles[-1].T_world_lead)
    np.testing.assert_allclose(end, se2.to_xytheta(lead[-1]), atol=0.02)  # x from the panel, not ICP's 0.7 m steps


def test_one_wrong_icp_result_does_not_bend_the_map():
    lead, follower = _straight_run()
    right, wrong = se2.from_xytheta(0.9, 0.0, 0.0), se2.from_xytheta(0.9, 0.2, math.radians(15))
    cycles = _cycles(lead, follower, lambda t: wrong if t == 5 else right, np.diag([1e4, 1e4, 1e5]),
                     start_error=np.zeros(3))
    optimize_cycles(cycles, GraphConfig())
    heading = [abs(se2.to_xytheta(c.T_world_lead)[2]) for c in cycles]
    assert max(heading) < math.radians(0.5)  # the robust kernel and the panel factors hold it
    np.testing.assert_allclose(se2.to_xytheta(cycles[-1].T_world_lead)[:2], se2.to_xytheta(lead[-1])[:2], atol=0.02)
