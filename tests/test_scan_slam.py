"""The submap back-end against ground truth: a loop that returns further off than the usual
closure search reaches is closed by the wide search, and only by it; a wide closure counts once
a second one agrees with it, a lookalike along a corridor never."""

import math

import gtsam
from gtsam.symbol_shorthand import X
import numpy as np
from pydantic import ValidationError
import pytest

from platoon_slam.config import ScanMappingConfig
from platoon_slam.geometry import se2
from platoon_slam.graph.closures2d import Closure
from platoon_slam.graph.scan_slam import PENDING, ScanSlam

from test_correlative import _box, _scan

STEP_M = 1.5
DRIFT_DEG = 0.25  # the chain's heading error each step: 33 degrees over the loop
SIGMA_DEG = 1.2  # what the chain claims per step: the return lies within 3 sigma, past 7 m


def _campus(rng) -> np.ndarray:
    """Buildings of random sizes strewn round a 60 x 40 m loop, none on its path."""
    walls = []
    for _ in range(150):
        x, y = rng.uniform(-15, 75), rng.uniform(-15, 55)
        w, h = rng.uniform(1, 5, 2)
        if -3 < x + w and x < 63 and -3 < y + h and y < 43 and not (3 < x and x + w < 57 and 3 < y and y + h < 37):
            continue  # on the path's band
        walls += _box(x, y, x + w, y + h)
    return np.array(walls, float)


LAP_SCANS = 134  # the scans of one lap: scan k + LAP_SCANS passes where scan k did


def _loop() -> np.ndarray:
    """Round the 60 x 40 m rectangle once and along its first side again, a scan every 1.5 m."""
    corners = np.array([[0, 0], [60, 0], [60, 40], [0, 40], [0, 0], [60, 0]], float)
    points = []
    for p, q in zip(corners[:-1], corners[1:]):
        n = round(np.linalg.norm(q - p) / STEP_M)
        points += [p + (q - p) * k / n for k in range(n)]
    points = np.array(points)
    heading = np.arctan2(*np.roll(points, -1, 0).T[::-1] - points.T[::-1])
    heading[-1] = heading[-2]
    return np.array([se2.from_xytheta(x, y, t) for (x, y), t in zip(points, np.unwrap(heading))])


def _drifted_chain(truth: np.ndarray):
    """The true steps each turned by DRIFT_DEG: the chain and its factors."""
    turn = se2.from_xytheta(0.0, 0.0, math.radians(DRIFT_DEG))
    chain = [truth[0]]
    factors = gtsam.NonlinearFactorGraph()
    factors.add(
        gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*se2.to_xytheta(truth[0])), gtsam.noiseModel.Constrained.All(3))
    )
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.05, 0.05, math.radians(SIGMA_DEG)]))
    for k in range(1, len(truth)):
        step = se2.inverse(truth[k - 1]) @ truth[k] @ turn
        chain.append(chain[-1] @ step)
        factors.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(*se2.to_xytheta(step)), noise))
    return chain, factors


def _mapped(cfg: ScanMappingConfig, seed: int = 0):
    """The back-end's result, and how far apart it puts the two passes of each place the loop
    passes twice (median, m), and how far apart the chain put them."""
    rng = np.random.default_rng(seed)
    walls, truth = _campus(rng), _loop()
    scans = [_scan(walls, se2.to_xytheta(T), rng) for T in truth]
    chain, factors = _drifted_chain(truth)
    result = ScanSlam(scans, chain, factors, cfg).run()
    return result, _apart(result.poses, truth), _apart(np.array(chain), truth)


def _apart(poses: np.ndarray, truth: np.ndarray) -> float:
    errors = []
    for k in range(LAP_SCANS, len(truth)):
        got = se2.inverse(poses[k - LAP_SCANS]) @ poses[k]
        true = se2.inverse(truth[k - LAP_SCANS]) @ truth[k]
        errors.append(np.linalg.norm((got - true)[:2, 2]))
    return float(np.median(errors))


def _residuals_within(result, cfg: ScanMappingConfig) -> bool:
    """Whether every accepted closure lies within ``submaps.max_residual`` of the solved poses."""
    limit_m, limit_deg = cfg.submaps.max_residual
    for c in (c for c in result.closures if c.accepted):
        error = se2.to_xytheta(se2.inverse(c.T) @ se2.inverse(result.poses[c.earlier]) @ result.poses[c.later])
        if math.hypot(error[0], error[1]) > limit_m or abs(math.degrees(error[2])) > limit_deg:
            return False
    return True


def test_a_loop_that_returns_beyond_the_usual_search_is_closed_by_the_wide_search():
    cfg = ScanMappingConfig()
    result, apart, drift = _mapped(cfg)
    wide = [c for c in result.closures if c.accepted and c.window[0] > cfg.submaps.window_m[1]]
    assert drift > cfg.submaps.window_m[1]  # the return is further off than the usual search reaches
    assert wide, "no closure from the wide search"
    assert apart < 0.3, f"the two passes lie {apart:.2f} m apart (the chain's {drift:.1f} m)"
    truth = _loop()
    assert _residuals_within(result, cfg)
    for c in (c for c in result.closures if c.accepted):  # each against the truth, not the solution
        true = se2.inverse(truth[c.earlier]) @ truth[c.later]
        assert np.linalg.norm((c.T - true)[:2, 2]) < 0.3


def test_without_the_wide_search_the_same_loop_stays_open():
    cfg = ScanMappingConfig.model_validate({"submaps": {"wide_every": 10_000}})
    result, apart, drift = _mapped(cfg)
    assert not any(c.accepted for c in result.closures)
    assert apart > 0.5 * drift


def test_a_wide_closure_counts_once_a_second_one_agrees_and_a_lookalike_never():
    truth = np.array([se2.from_xytheta(float(k), 0.0, 0.0) for k in range(20)])  # down a corridor, 1 m a scan
    chain, factors = _drifted_chain(truth)
    slam = ScanSlam([np.zeros((0, 2))] * 20, list(chain), factors, ScanMappingConfig())
    for k in range(20):
        slam._add_scan(k)
    narrow = (1.0, math.radians(10.0))  # the usual search's window

    def closure(later, earlier, moves):  # a closure moving the later scan this far along the corridor
        T = se2.inverse(chain[earlier]) @ chain[later] @ se2.from_xytheta(moves, 0.0, 0.0)
        return Closure(0, earlier, later, True, "score 0.8", T, np.eye(3) * 1e-4, 0.8, (20.0, 1.0))

    def judge(k, found):
        judged, confirmed = slam._confirmed(k, found, narrow)
        slam.closures += judged
        return judged, confirmed

    near, _ = judge(10, [closure(10, 0, 0.5)])  # what the usual search would have found stands
    assert near[0].accepted
    first, _ = judge(12, [closure(12, 2, 5.0)])
    assert not first[0].accepted and first[0].reason.startswith(PENDING)
    lookalike, confirmed = judge(17, [closure(17, 7, 8.0)])  # the next door along
    assert not lookalike[0].accepted and not confirmed
    second, confirmed = judge(18, [closure(18, 8, 5.0)])
    assert second[0].accepted and [c.later for c in confirmed] == [12]
    assert slam.closures[1].accepted and slam.closures[1].reason == "score 0.8"
    assert not slam.closures[2].accepted  # the lookalike agrees with neither


def test_a_wide_window_narrower_than_the_usual_one_is_refused():
    with pytest.raises(ValidationError, match="wide_window_m"):
        ScanMappingConfig.model_validate({"submaps": {"wide_window_m": 3.0}})


def test_the_wide_search_takes_beside_the_nearest_submaps_those_that_look_like_the_scan():
    from types import SimpleNamespace

    from platoon_slam.graph.scan_slam import _alike, _look

    rng = np.random.default_rng(0)
    room = rng.uniform(1, 30, (300, 2))  # a place's returns, robot frame
    corridor = np.column_stack([rng.uniform(0, 40, 300), rng.choice([-1.0, 1.0], 300)])
    turned = se2.transform_points(se2.from_xytheta(0.0, 0.0, math.radians(35)), room)
    np.testing.assert_allclose(_look(turned, 40.0), _look(room, 40.0))  # the look ignores the heading
    looks = np.array([_look(corridor, 40.0)] * 6 + [_look(room, 40.0)] * 2)
    ranked = [SimpleNamespace(index=i, nodes=(2 * i, 2 * i + 1)) for i in range(4)]  # nearest first
    # of four, the two nearest, then the one whose scans look like the room (submap 3), then the nearer
    assert [s.index for s in _alike(ranked, 4, _look(room, 40.0), looks)] == [0, 1, 3, 2]
    assert [s.index for s in _alike(ranked, 3, _look(room, 40.0), looks)] == [0, 3, 1]


BENT = 15  # the scan the chain misplaced in the test below
BENT_DEG = 5.0


def _bent(cfg: ScanMappingConfig):
    """The loop with the chain true but for scan BENT, turned BENT_DEG (a step the wheels alone
    placed, the next one registered back): the back-end's result and the truth."""
    rng = np.random.default_rng(1)
    walls, truth = _campus(rng), _loop()
    scans = [_scan(walls, se2.to_xytheta(T), rng) for T in truth]
    chain = list(truth)
    chain[BENT] = truth[BENT] @ se2.from_xytheta(0.0, 0.0, math.radians(BENT_DEG))
    factors = gtsam.NonlinearFactorGraph()
    fixed = gtsam.noiseModel.Constrained.All(3)
    factors.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*se2.to_xytheta(chain[0])), fixed))
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.05, 0.05, math.radians(0.5)]))
    for k in range(1, len(chain)):
        step = gtsam.Pose2(*se2.to_xytheta(se2.inverse(chain[k - 1]) @ chain[k]))
        factors.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), step, noise))
    return ScanSlam(scans, chain, factors, cfg).run(), truth


def _heading_errors(closures: list, truth: np.ndarray) -> list[tuple[int, float]]:
    """(earlier, degrees) of each accepted closure's heading against the truth's."""
    out = []
    for c in (c for c in closures if c.accepted):
        error = se2.to_xytheta(se2.inverse(se2.inverse(truth[c.earlier]) @ truth[c.later]) @ c.T)[2]
        out.append((c.earlier, abs(math.degrees(error))))
    return out


def test_a_closure_is_not_tied_to_a_scan_the_chain_misplaced():
    result, truth = _bent(ScanMappingConfig())
    assert _residuals_within(result, ScanMappingConfig())
    errors = _heading_errors(result.closures, truth)
    near_bent = [c for c in result.closures if c.accepted and abs(c.earlier - BENT) <= 5]
    assert near_bent, "no closure where the second lap passes the misplaced scan"
    assert all(earlier != BENT for earlier, _ in errors)
    assert max(e for _, e in errors) < 1.0
    # tied to the nearest scan whatever it agrees with, a closure carries the misplaced scan's error
    careless = _heading_errors(_bent(ScanMappingConfig(submaps={"anchor_agreement": 0.0}))[0].closures, truth)
    assert any(earlier == BENT and e > BENT_DEG - 1.0 for earlier, e in careless)
