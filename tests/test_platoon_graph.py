"""The fused platoon graph: panel and ICP weighed by their uncertainty (beyond the paper)."""

import math

import numpy as np
import pytest

from platoon_slam.config import GraphConfig, ICPConfig, LoopClosureConfig, PanelNoiseConfig
from platoon_slam.geometry import se2
from platoon_slam.graph.platoon_graph import optimize_cycles
from platoon_slam.mapper import CycleEstimate, CycleMeasurements, CyclePoses
from platoon_slam.geometry.se3 import planar
from platoon_slam.registration.icp2d import ICPResult

CONSTANT_PANEL = PanelNoiseConfig(error_model=None, sigma_m=0.01, sigma_deg=0.5)


def _straight_run(n=12, step=0.9, gap=1.0):
    lead = [se2.from_xytheta(step * t, 0.0, 0.0) for t in range(n)]
    follower = [se2.from_xytheta(step * t - gap, 0.0, 0.0) for t in range(n)]
    return lead, follower


def _cycle(t, lead, follower, m1, m2, icp):
    """A cycle with both panels measured (m1, m2) and its ICP result used."""
    measured = CycleMeasurements(m1, m2, icp, icp_used=t > 0)
    return CycleEstimate(t, float(t), CyclePoses(lead, follower, 0.0), measured)


def _cycles(lead, follower, icp_T, icp_info, start_error):
    cycles = []
    for t in range(len(lead)):
        m1 = se2.inverse(follower[t - 1]) @ lead[t] if t else None
        m2 = se2.inverse(follower[t]) @ lead[t]
        T = icp_T(t) if callable(icp_T) else icp_T
        icp = ICPResult(T, True, 5, 0.003, 500, 0.95, icp_info) if t else None
        # The initial values are off: the graph has to find the poses from its factors.
        guess = se2.from_xytheta(*(se2.to_xytheta(lead[t]) + (start_error * t if t else 0)))
        cycles.append(_cycle(t, guess, guess @ se2.inverse(m2), m1, m2, icp))
    return cycles


def test_along_a_straight_tube_the_panel_decides_and_across_icp_helps():
    lead, follower = _straight_run()
    # ICP in a straight tube: wrong along the axis (0.7 instead of 0.9 m) but sure of y and
    # heading; its information says so (weak along x).
    icp_T = se2.from_xytheta(0.7, 0.0, 0.0)
    info = np.diag([1e-2, 1e6, 1e7])
    cycles = _cycles(lead, follower, icp_T, info, start_error=np.array([0.05, 0.03, 0.01]))
    optimize_cycles(cycles, GraphConfig(panel=CONSTANT_PANEL, icp_information_scale=1.0))
    end = se2.to_xytheta(cycles[-1].poses.T_world_lead)
    np.testing.assert_allclose(end, se2.to_xytheta(lead[-1]), atol=0.02)  # x from the panel, not ICP's 0.7 m steps


def test_one_wrong_icp_result_does_not_bend_the_map():
    lead, follower = _straight_run()
    right, wrong = se2.from_xytheta(0.9, 0.0, 0.0), se2.from_xytheta(0.9, 0.2, math.radians(15))
    cycles = _cycles(
        lead, follower, lambda t: wrong if t == 5 else right, np.diag([1e4, 1e4, 1e5]), start_error=np.zeros(3)
    )
    optimize_cycles(cycles, GraphConfig())
    heading = [abs(se2.to_xytheta(c.poses.T_world_lead)[2]) for c in cycles]
    assert max(heading) < math.radians(0.5)  # the robust kernel and the panel factors hold it
    np.testing.assert_allclose(
        se2.to_xytheta(cycles[-1].poses.T_world_lead)[:2], se2.to_xytheta(lead[-1])[:2], atol=0.02
    )


def _true_lead_poses(bag, stamps):
    from platoon_slam.datasets import Recording
    from platoon_slam.evaluation.report import associate, ground_truth_poses

    with Recording(bag) as rec:
        return associate(np.asarray(stamps), *ground_truth_poses(rec, "lead"))


@pytest.fixture(scope="module")
def hallway_bag(tmp_path_factory):
    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate

    bag = tmp_path_factory.mktemp("hallway") / "hall.mcap"
    simulate(validate({"seed": 3, "world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}}), bag)
    return bag


@pytest.mark.parametrize("dof", [3, 6])
def test_hallway_loop_closes(hallway_bag, dof):
    from platoon_slam.config import MappingConfig
    from platoon_slam.evaluation import metrics
    from platoon_slam.mapper import map_recording

    bag = hallway_bag
    result = map_recording(bag, MappingConfig.model_validate({"method": "graph", "graph": {"dof": dof}}))
    accepted = [lc for lc in result.loop_closures if lc.accepted]
    assert accepted and all(lc.later - lc.earlier > 70 for lc in accepted)
    stamps, est = result.trajectory("lead")
    gt = _true_lead_poses(bag, stamps * 1e-9)
    # Issue 4's target for the hallway: end-position error <= 0.10 m (paper 0.63 m).
    assert metrics.end_error(est, gt) < 0.10


@pytest.mark.parametrize("dof", [3, 6])
def test_false_loop_closure_candidates_are_rejected(tmp_path, dof):
    from platoon_slam.config import GraphConfig, LoopClosureConfig, MappingConfig, validate
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate

    bag = tmp_path / "tube.mcap"
    simulate(validate({"seed": 2, "world": {"type": "lava-tube", "length": 20.0}}), bag)
    # Every scan is offered an earlier one 5+ cycles back, anywhere within 30 m: in a tube
    # without loops each such candidate is a different place.
    cfg = MappingConfig(
        method="graph", graph=GraphConfig(loop=LoopClosureConfig(radius_m=30.0, min_separation=5), dof=dof)
    )
    result = map_recording(bag, cfg)
    assert len(result.loop_closures) >= 5
    stamps = [c.stamp for c in result.cycles]
    gt = _true_lead_poses(bag, stamps)
    rejected = 0
    for lc in result.loop_closures:
        true_rel = np.linalg.inv(gt[lc.earlier]) @ gt[lc.later]
        if lc.accepted:  # no false closure: a wrong match is off by metres or tens of degrees
            T = lc.T if dof == 3 else planar(lc.T)
            err = se2.to_xytheta(se2.inverse(planar(true_rel)) @ T)
            assert np.hypot(err[0], err[1]) < 0.2 and abs(err[2]) < math.radians(3), (lc.earlier, lc.later, err)
        else:
            rejected += 1
    assert rejected >= 3  # scans metres apart in a winding tube do not all register


def test_reported_covariance_matches_monte_carlo():
    """The end-position covariance the graph reports against the spread of its own end
    positions over many noisy realisations of the same run."""
    rng = np.random.default_rng(1)
    lead, follower = _straight_run(n=10)
    cfg = GraphConfig(panel=CONSTANT_PANEL, icp_information_scale=1.0, loop=LoopClosureConfig(enabled=False))
    icp_sigma = np.array([0.05, 0.005, math.radians(0.2)])  # weak along the axis
    icp_info = np.diag(1 / icp_sigma**2)
    panel_sigma = np.array([0.01, 0.01, math.radians(0.5)])

    def noisy(T, sigma):
        return T @ se2.from_xytheta(*rng.normal(0, sigma))

    ends, reported = [], []
    for _ in range(300):
        cycles = []
        for t in range(len(lead)):
            m1 = noisy(se2.inverse(follower[t - 1]) @ lead[t], panel_sigma) if t else None
            m2 = noisy(se2.inverse(follower[t]) @ lead[t], panel_sigma)
            icp = (
                ICPResult(noisy(se2.inverse(lead[t - 1]) @ lead[t], icp_sigma), True, 5, 0.003, 500, 0.95, icp_info)
                if t
                else None
            )
            cycles.append(_cycle(t, lead[t].copy(), follower[t].copy(), m1, m2, icp))
        _, cov, _ = optimize_cycles(cycles, cfg)
        ends.append(cycles[-1].poses.T_world_lead[:2, 2])
        reported.append(cov)
    sample = np.cov(np.array(ends).T)
    reported = np.mean(reported, axis=0)
    # 300 samples: the sample variances are within about 15 % of the truth.
    np.testing.assert_allclose(np.diag(sample), np.diag(reported), rtol=0.25)


def _corridor_slice(rng, length=8.0, doors=(1.3, 4.1, 6.6)):
    """A horizontal slice of a 2 m corridor along x with door recesses in one wall, 1 cm apart."""
    x = np.arange(-length / 2, length / 2, 0.01)
    left = np.column_stack([x, np.full_like(x, 1.0)])
    for d in doors:  # recesses 15 cm deep, 0.9 m wide
        inside = np.abs(x - (d - length / 2)) < 0.45
        left[inside, 1] += 0.15
    right = np.column_stack([x, np.full_like(x, -1.0)])
    return np.vstack([left, right]) + rng.normal(0, 0.002, (2 * len(x), 2))


def test_a_loop_closure_beyond_icp_reach_is_found_by_searching_the_uncertainty():
    from platoon_slam.graph.platoon_graph import verify_slice_closure

    rng = np.random.default_rng(0)
    target = _corridor_slice(rng)
    truth = se2.from_xytheta(0.2, 0.05, math.radians(1.0))
    source = se2.transform_points(se2.inverse(truth), _corridor_slice(rng))
    seed = truth @ se2.from_xytheta(0.8, -0.1, math.radians(2.5))  # the drifted estimate
    cfg = GraphConfig()
    _, ok, _ = verify_slice_closure(source, target, seed, cfg, ICPConfig())
    assert not ok  # from the estimate alone ICP cannot reach it
    res, ok, reason = verify_slice_closure(source, target, seed, cfg, ICPConfig(), (1.2, math.radians(4.0)))
    assert ok, reason
    err = se2.to_xytheta(se2.inverse(truth) @ res.T)
    # Along the corridor only the door recesses' edges hold it; across, both walls do.
    assert abs(err[0]) < 0.05 and abs(err[1]) < 0.01 and abs(err[2]) < math.radians(0.2)


def test_robust_noise_floor_adds_to_the_covariance():
    from platoon_slam.graph.platoon_graph import robust_noise, sigma_floor

    information = np.diag([4e6, 1e4, 0.0])  # the third direction unconstrained
    noise = robust_noise(information, 0.25, 2.0, floor=sigma_floor([0.01, 0.01, 0.02]))
    cov = np.linalg.inv(noise.noise().information())
    # 1 / (0.25 * 4e6) + 0.01^2, 1 / (0.25 * 1e4) + 0.01^2; the free direction stays free.
    np.testing.assert_allclose(np.diag(cov)[:2], [1e-6 + 1e-4, 4e-4 + 1e-4], rtol=1e-6)
    assert cov[2, 2] > 1e6
    # A floor along one direction only (as a neighbourhood fit across a blinded step gets):
    # the covariance grows by s^2 v v^T, and not across v.
    along = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    firm = np.diag([1e6, 1e6, 1e6])
    cov = np.linalg.inv(robust_noise(firm, 1.0, 2.0, floor=0.05**2 * np.outer(along, along)).noise().information())
    expected = np.linalg.inv(firm + 1e-9 * np.eye(3)) + 0.05**2 * np.outer(along, along)
    np.testing.assert_allclose(cov, expected, rtol=1e-6, atol=1e-12)
