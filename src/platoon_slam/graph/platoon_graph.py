"""The platoon as one factor graph (beyond the paper; GTSAM, batch Levenberg-Marquardt).

Variables: the lead's and the follower's planar poses at every cycle. Factors: the two panel
measurements of each cycle (Eqs. 1-4 as relative-pose factors, lead seen from the follower),
and ICP between consecutive lead scans with the covariance its own Hessian implies, so that
where ICP is weak (along a straight tube) the panel decides, and where the panel is weak
(its heading) ICP helps. The first lead pose is the map frame.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Optional, Sequence

import gtsam
from gtsam.symbol_shorthand import F, L
import numpy as np

from ..config import GraphConfig, ICPConfig
from ..geometry import se2
from ..platoon.error_model import panel_sigmas
from ..progress import Progress, silent
from ..registration.icp2d import icp2d
from .pose_graph import to_pose_graph
from .solver import eliminate_qr, levenberg_marquardt

# Keys: L(t), F(t) the lead and the follower at cycle t; a longer platoon's followers behind
# the first: robot_key.

log = logging.getLogger(__name__)


def robot_key(k: int, t: int) -> int:
    """The key of the platoon's robot k at cycle t: the lead L(t), the first follower F(t), the
    ones behind it M(t), N(t), ..."""
    return L(t) if k == 0 else F(t) if k == 1 else gtsam.symbol(chr(ord("M") + k - 2), t)


def platoon_size(cycles: list) -> int:
    """How many robots the cycles' estimates hold: the pair and the followers behind it."""
    return 1 + max((m.position for c in cycles for m in c.measured.behind.values()), default=1)


def vertex_ids(cycles: int, robots: int = 2) -> dict[int, int]:
    """The platoon graph's keys as g2o vertex ids: robot k at cycle t is robots * t + k (a
    pair: the lead 2t, the follower 2t + 1)."""
    return {robot_key(k, t): robots * t + k for t in range(cycles) for k in range(robots)}


CLOSURE_SPACING = 3  # after an accepted loop closure, the next candidate at least this many cycles on


def _pose(T: np.ndarray) -> gtsam.Pose2:
    x, y, th = se2.to_xytheta(T)
    return gtsam.Pose2(x, y, th)


def _matrix(p: gtsam.Pose2) -> np.ndarray:
    return se2.from_xytheta(p.x(), p.y(), p.theta())


@dataclass(frozen=True)
class LoopClosure:
    earlier: int  # cycle index
    later: int
    accepted: bool
    reason: str
    T: np.ndarray  # T_earlier_later from ICP
    information: np.ndarray  # ICP's (3,3)


def closure_factor(cfg: GraphConfig, key=L):
    """A 2D loop closure's factor between ``key(earlier)`` and ``key(later)``: its ICP step,
    robust, its sigmas floored."""
    floor = sigma_floor([cfg.loop.sigma_floor_m, cfg.loop.sigma_floor_m, math.radians(cfg.loop.sigma_floor_deg)])

    def factor(lc: LoopClosure):
        noise = robust_noise(lc.information, cfg.icp_information_scale, cfg.icp_cauchy, floor)
        return gtsam.BetweenFactorPose2(key(lc.earlier), key(lc.later), _pose(lc.T), noise)

    return factor


def _panel_noise(cfg: GraphConfig, T_follower_lead: np.ndarray):
    position, heading = panel_sigmas(cfg.panel, T_follower_lead)
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([position, position, heading]))


def _add_cycle(graph, cycles: list, t: int, cfg: GraphConfig) -> int:
    """Cycle t's factors: its panel measurements, its ICP step (1 if used) and, without a
    step-1 panel, its dead-reckoned step."""
    c, m = cycles[t], cycles[t].measured
    if m.T_F_L_2 is not None:  # step 2: lead(t) seen from follower(t)
        graph.add(gtsam.BetweenFactorPose2(F(t), L(t), _pose(m.T_F_L_2), _panel_noise(cfg, m.T_F_L_2)))
    if t == 0:
        return 0
    if m.T_F_L_1 is not None:  # step 1: lead(t) seen from follower(t-1)
        graph.add(gtsam.BetweenFactorPose2(F(t - 1), L(t), _pose(m.T_F_L_1), _panel_noise(cfg, m.T_F_L_1)))
    used = 0
    if m.icp is not None and m.icp_used:
        noise = robust_noise(m.icp.information, cfg.icp_information_scale, cfg.icp_cauchy)
        graph.add(gtsam.BetweenFactorPose2(L(t - 1), L(t), _pose(m.icp.T), noise))
        used = 1
    if m.T_F_L_1 is None:
        # Without the step-1 panel only ICP ties this cycle to the last, and its robust
        # kernel may let go: keep the dead-reckoned step too, loosely.
        step = se2.inverse(cycles[t - 1].poses.T_world_lead) @ c.poses.T_world_lead
        graph.add(gtsam.BetweenFactorPose2(L(t - 1), L(t), _pose(step), gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
    return used


def _add_behind(graph, cycles: list, t: int, name: str, cfg: GraphConfig) -> None:
    """Follower ``name`` (behind the first follower) at cycle t: its panel measurements of the
    robot ahead (the nearest still in the platoon), as the first follower's of the lead; seen
    in neither step, it keeps its estimate relative to the robot ahead, loosely; without a
    step-1 panel, its dead-reckoned step, loosely too."""
    c, m = cycles[t], cycles[t].measured.behind[name]
    key, ahead = robot_key(m.position, t), robot_key(m.ahead_position, t)
    if m.T_2 is not None:
        graph.add(gtsam.BetweenFactorPose2(key, ahead, _pose(m.T_2), _panel_noise(cfg, m.T_2)))
    else:
        T_ahead = {0: c.poses.T_world_lead, 1: c.poses.T_world_follower}.get(m.ahead_position)
        rel = se2.inverse(c.poses.behind[m.ahead] if T_ahead is None else T_ahead) @ c.poses.behind[name]
        graph.add(gtsam.BetweenFactorPose2(ahead, key, _pose(rel), gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
    if t == 0 or name not in cycles[t - 1].measured.behind:
        return
    before = robot_key(m.position, t - 1)
    if m.T_1 is not None:
        graph.add(gtsam.BetweenFactorPose2(before, ahead, _pose(m.T_1), _panel_noise(cfg, m.T_1)))
    else:
        step = se2.inverse(cycles[t - 1].poses.behind[name]) @ c.poses.behind[name]
        graph.add(gtsam.BetweenFactorPose2(before, key, _pose(step), gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))


def optimize_cycles(
    cycles: list, cfg: GraphConfig, icp_cfg: ICPConfig = ICPConfig(), slices=None, progress: Progress = silent
) -> tuple[list[LoopClosure], Optional[np.ndarray], object]:
    """Replace each cycle's lead and follower poses by the graph's optimum (in place); with
    loop closure and ``slices(position)`` (a cycle's horizontal slice, or its block's, in its
    heading frame), optimise, look for closures near the optimum, and optimise again. Returns
    the loop closures, the (2,2) covariance of the last lead position (world axes) and the
    solved graph as a g2o pose graph (vertex_ids)."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for t, c in enumerate(cycles):
        values.insert(L(t), _pose(c.poses.T_world_lead))
        values.insert(F(t), _pose(c.poses.T_world_follower))
        for name, m in c.measured.behind.items():
            values.insert(robot_key(m.position, t), _pose(c.poses.behind[name]))
            _add_behind(graph, cycles, t, name, cfg)
    graph.add(
        gtsam.PriorFactorPose2(L(0), _pose(cycles[0].poses.T_world_lead), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6))
    )  # the gauge
    used_icp = sum(_add_cycle(graph, cycles, t, cfg) for t in range(len(cycles)))
    for t, c in enumerate(cycles):  # a follower seen in neither step keeps its estimate, loosely
        if c.measured.T_F_L_2 is None and (t + 1 >= len(cycles) or cycles[t + 1].measured.T_F_L_1 is None):
            graph.add(
                gtsam.BetweenFactorPose2(
                    L(t),
                    F(t),
                    _pose(se2.inverse(c.poses.T_world_lead) @ c.poses.T_world_follower),
                    gtsam.noiseModel.Isotropic.Sigma(3, 0.5),
                )
            )
    progress("optimising the graph", 0, None)
    result = optimize(graph, values)
    closures: list[LoopClosure] = []
    if cfg.loop.enabled and slices is not None:
        closures = slice_closures(slices, len(cycles), L, graph, result, cfg, icp_cfg, progress=progress)
        progress("optimising with the loop closures", 0, None)
        result = close_loops(graph, result, closures, closure_factor(cfg))
    log.info(
        "platoon graph: %d cycles, %d factors (%d ICP), loop closures %d accepted of %d candidates",
        len(cycles),
        graph.size(),
        used_icp,
        sum(lc.accepted for lc in closures),
        len(closures),
    )
    for t, c in enumerate(cycles):
        c.poses.T_world_lead = _matrix(result.atPose2(L(t)))
        c.poses.T_world_follower = _matrix(result.atPose2(F(t)))
        for name, m in c.measured.behind.items():
            c.poses.behind[name] = _matrix(result.atPose2(robot_key(m.position, t)))
    last = len(cycles) - 1
    progress("the end pose's covariance", 0, None)
    body = end_covariance(graph, result, L(last))
    R = cycles[last].poses.T_world_lead[:2, :2]
    ids = vertex_ids(len(cycles), platoon_size(cycles))
    solved = to_pose_graph(graph, result, {key: i for key, i in ids.items() if result.exists(key)})
    return closures, None if body is None else R @ body[:2, :2] @ R.T, solved  # tangent: [x, y, theta]


def odometry_noise(distance: float, turn: float, fraction: float, floor_m: float, floor_rad: float):
    """Wheel odometry over one step as a Pose2 between factor's noise: ``fraction`` of the
    distance per axis (at least ``floor_m``), ``floor_rad`` plus a tenth of the turn."""
    sigma_xy = max(floor_m, fraction * distance)
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_xy, sigma_xy, floor_rad + 0.1 * abs(turn)]))


def sigma_floor(sigmas) -> np.ndarray:
    """The covariance of independent floors, one σ per tangent axis (for ``robust_noise``)."""
    return np.diag(np.square(sigmas))


def robust_noise(information: np.ndarray, scale: float, cauchy: float, floor: Optional[np.ndarray] = None):
    """A registration's information, deflated by ``scale`` (J^T J / sigma^2 treats correlated
    residuals as independent), under a Cauchy kernel so that a wrong match barely pulls.
    ``floor`` (a covariance in the tangent's order; ``sigma_floor`` makes one from sigmas) is
    added to its covariance: what no residual shows, such as a bias of the registration itself."""
    info = scale * information + 1e-9 * np.eye(len(information))
    if floor is not None:  # (info^-1 + D)^-1 = info (I + D info)^-1, without inverting info
        info = info @ np.linalg.inv(np.eye(len(info)) + floor @ info)
        info = 0.5 * (info + info.T)
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Cauchy.Create(cauchy), gtsam.noiseModel.Gaussian.Information(info)
    )


def close_loops(graph, result, closures: list[LoopClosure], factor):
    """Add ``factor(lc)`` for every accepted closure and optimise again from ``result``."""
    accepted = [lc for lc in closures if lc.accepted]
    for lc in accepted:
        graph.add(factor(lc))
    return optimize(graph, result) if accepted else result


def closures_along(
    count: int,
    closure_for,
    proposed: Sequence[tuple[int, int]] = (),
    progress: Progress = silent,
    phase: str = "closing loops (poses checked)",
) -> list[LoopClosure]:
    """``closure_for(t, None)`` (a judged LoopClosure, or None without a candidate) for each
    cycle t, skipping the cycles just after an accepted one; then ``closure_for(t, s)`` for
    each proposed pair (s, t) (``loop.candidates``: from place recognition or an operator,
    which may be wrong), verified the same way. ``progress`` hears of each pose checked."""
    out, last_closed, closed = [], -np.inf, 0
    total = count + len(proposed)
    for t in range(count):
        progress(phase, t, total, f"{closed} closed")
        if t - last_closed < CLOSURE_SPACING:
            continue
        lc = closure_for(t, None)
        if lc is not None:
            out.append(lc)
            closed += lc.accepted
            last_closed = t if lc.accepted else last_closed
    for k, (s, t) in enumerate(proposed):
        progress(phase, count + k, total, f"{closed} closed")
        if not (0 <= s < t < count):
            log.warning(
                "loop candidate %d -> %d ignored: expected two mapped cycles, the earlier first (0 to %d)",
                s,
                t,
                count - 1,
            )
            continue
        lc = closure_for(t, s)
        if lc is not None:
            out.append(replace(lc, reason=f"proposed: {lc.reason}"))
            closed += lc.accepted
    progress(phase, total, total, f"{closed} closed")
    return out


def lazy_uncertainty(graph, result, position: slice, heading: int):
    """``search(key)``: the 3-sigma uncertainty of a pose (see ``uncertainty``), with the
    marginals computed when first asked for; (0, 0) where there are none."""
    computed: list = []

    def search(key) -> tuple[float, float]:
        if not computed:
            computed.append(marginals(graph, result))
        return (0.0, 0.0) if computed[0] is None else uncertainty(computed[0], key, position, heading)

    return search


def marginals(graph, result) -> Optional[gtsam.GaussianBayesTree]:
    """The graph linearised at the optimum and eliminated by QR: its ``marginalCovariance(key)``
    is a variable's marginal, as GTSAM's Marginals give it (which factor by Cholesky, and a
    kilometre's conditioning defeats that). Every variable gets a weak prior (100 m, 100 rad):
    where a robust kernel has all but let go of the only factors along some direction, it caps
    the covariance of what the data do not determine and leaves the rest as it is. None
    (logged) if even that fails."""
    regularised = gtsam.NonlinearFactorGraph(graph)
    for key in result.keys():
        regularised.add(_weak_prior(result, key, 100.0))
    try:
        return eliminate_qr(regularised.linearize(result))
    except RuntimeError as err:
        log.warning("no covariances: %s", str(err).strip().splitlines()[0])
        return None


def _weak_prior(values: gtsam.Values, key: int, sigma: float):
    """A prior at the variable's own value, whichever of our variable types it is."""
    for get, prior, dim in (
        ("atPose2", gtsam.PriorFactorPose2, 3),
        ("atPose3", gtsam.PriorFactorPose3, 6),
        ("atRot3", gtsam.PriorFactorRot3, 3),
    ):
        try:
            value = getattr(values, get)(key)
        except RuntimeError:
            continue
        return prior(key, value, gtsam.noiseModel.Isotropic.Sigma(dim, sigma))
    raise TypeError(f"no prior for variable {gtsam.Symbol(key).string()}")


def end_covariance(graph, result, key) -> Optional[np.ndarray]:
    """The marginal covariance of one variable: the linearised graph eliminated by QR with that
    variable last, so its own conditional is its marginal. (GTSAM's Marginals factor by
    Cholesky, which a 1 km run's conditioning defeats, weak priors or not.) None (logged) if
    even that fails."""
    linear = graph.linearize(result)
    ordering = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(linear, [key])
    try:
        conditional = linear.eliminateSequential(ordering, gtsam.EliminateQR).back()
        return np.linalg.inv(conditional.information())
    except (RuntimeError, np.linalg.LinAlgError) as err:
        log.warning("no end covariance: %s", (str(err).strip().splitlines() or [type(err).__name__])[0])
        return None


def optimize(graph, values):
    """Batch Levenberg-Marquardt (graph/solver.py: GTSAM's algorithm, driven from Python)."""
    return levenberg_marquardt(graph, values, max_iterations=100)


def nearest_earlier(positions: np.ndarray, t: int, cfg: GraphConfig) -> Optional[int]:
    """The loop-closure candidate for pose t: the nearest pose at least ``loop.min_separation``
    cycles earlier, if within ``loop.radius_m`` in the current estimate."""
    earlier = np.arange(0, t - cfg.loop.min_separation + 1)
    if not len(earlier):
        return None
    d = np.linalg.norm(positions[earlier] - positions[t], axis=1)
    return int(earlier[np.argmin(d)]) if d.min() <= cfg.loop.radius_m else None


def verify_slice_closure(
    source, target, seed, cfg: GraphConfig, icp_cfg: ICPConfig, search: tuple[float, float] = (0.0, 0.0)
):
    """ICP of one horizontal slice to an earlier one, and whether it is a closure: settled,
    overlapping, tight, consistent with the estimate and (``loop.min_conditioning``) not
    degenerate. ``search`` is the estimate's 3-sigma uncertainty (m, rad): where it is wider
    than ICP's reach, ICP also starts from a grid over it and the tightest settled result is
    taken. Returns (result, accepted, reason)."""
    res, ok, reason = _register_closure(source, target, seed, cfg, icp_cfg, search)
    ratio = conditioning(res.information[:2, :2])
    if ok and ratio < cfg.loop.min_conditioning:
        # A corridor registers anywhere along its axis: such a closure says nothing there but
        # lets a wrong match through (ACES: 28 of 61 closures wrong without this).
        ok, reason = False, f"degenerate (translation information ratio {ratio:.3f})"
    return res, ok, reason


def conditioning(information: np.ndarray) -> float:
    """Weakest over strongest eigenvalue of a registration's (translational) information: 0
    where a direction is not constrained at all (a corridor's axis)."""
    w = np.linalg.eigvalsh(information)
    return float(w[0] / w[-1]) if w[-1] > 0 else 0.0


def _register_closure(source, target, seed, cfg: GraphConfig, icp_cfg: ICPConfig, search: tuple[float, float]):
    reach = (
        max(2 * icp_cfg.max_correction, min(search[0], cfg.loop.search_max_m)),
        max(math.radians(icp_cfg.max_correction_deg), search[1]),
    )
    res = icp2d(source, target, seed, icp_cfg)
    ok, reason = _judge(res, seed, cfg, icp_cfg, reach)
    if ok or reach[0] <= 2 * icp_cfg.max_correction:
        return res, ok, reason
    best = None
    for start in _best_starts(source, target, seed, reach, cfg.loop.search_step_m, icp_cfg):
        candidate = icp2d(source, target, start, icp_cfg)
        if _judge(candidate, seed, cfg, icp_cfg, reach)[0] and (best is None or candidate.rmse < best.rmse):
            best = candidate
    if best is None:
        return res, False, reason + f" (also from {reach[0]:.2f} m around the estimate)"
    return best, True, f"registered after a search {reach[0]:.2f} m around the estimate"


def _judge(res, seed, cfg: GraphConfig, icp_cfg: ICPConfig, reach: tuple[float, float]) -> tuple[bool, str]:
    jump = se2.to_xytheta(se2.inverse(seed) @ res.T)
    if not (res.converged or res.last_step < icp_cfg.settled_step):
        return False, "did not converge"
    if res.fitness < cfg.loop.min_fitness:
        return False, f"fitness {res.fitness:.2f}"
    if res.rmse > cfg.loop.max_rmse_m:
        return False, f"rmse {res.rmse:.3f} m"
    if np.hypot(jump[0], jump[1]) > reach[0] or abs(jump[2]) > reach[1]:
        return False, (
            f"inconsistent with the estimate by {np.hypot(jump[0], jump[1]):.2f} m, {math.degrees(jump[2]):.1f} deg"
        )
    return True, "registered"


def _best_starts(
    source, target, seed: np.ndarray, reach: tuple[float, float], step: float, icp_cfg: ICPConfig, keep: int = 5
):
    """Where to start ICP over the uncertainty: a grid (offsets ``step`` apart within the
    radius, headings 2 degrees apart, at most 4 degrees either way), each start refined by a few
    iterations of ICP on a third of the points; the ``keep`` tightest of those. Overlap alone
    cannot rank them in a corridor, where every offset along the axis overlaps as well."""
    offsets = np.arange(-reach[0], reach[0] + 1e-9, step)
    turn = min(reach[1], math.radians(4.0))
    turns = np.arange(-turn, turn + 1e-9, math.radians(2.0))
    quick = icp_cfg.model_copy(update={"iterations": 8, "min_inliers": 10})
    sparse = source[::3]
    results = []
    for dx in offsets:
        for dy in offsets:
            if math.hypot(dx, dy) > reach[0]:
                continue
            for dth in turns:
                r = icp2d(sparse, target, seed @ se2.from_xytheta(dx, dy, dth), quick)
                if r.fitness > 0.5 * icp_cfg.min_fitness:
                    results.append((r.rmse, r.T))
    results.sort(key=lambda item: item[0])
    return [T for _, T in results[:keep]]


def uncertainty(marginals, key, position: slice, heading: int) -> tuple[float, float]:
    """3-sigma of a pose's position (largest axis, m) and heading (rad) from GTSAM marginals."""
    cov = marginals.marginalCovariance(key)
    return 3.0 * math.sqrt(max(np.linalg.eigvalsh(cov[position, position])[-1], 0.0)), 3.0 * math.sqrt(
        cov[heading, heading]
    )


def slice_closures(
    slices,
    count: int,
    key,
    graph,
    result,
    cfg: GraphConfig,
    icp_cfg: ICPConfig,
    skip: frozenset = frozenset(),
    progress: Progress = silent,
    phase: str = "closing loops (poses checked)",
) -> list[LoopClosure]:
    """Each later scan of ``count`` against the nearest earlier one far enough back, verified
    by ICP. ``slices(t)``: pose ``key(t)``'s 2D scan (None: no closure for it); pairs in
    ``skip`` (earlier, later) were tried before."""
    poses = [_matrix(result.atPose2(key(t))) for t in range(count)]
    xy = np.array([p[:2, 2] for p in poses])
    search = lazy_uncertainty(graph, result, slice(0, 2), 2)

    def closure_for(t: int, s: Optional[int]) -> Optional[LoopClosure]:
        scan = slices(t)
        if scan is None:
            return None
        s = nearest_earlier(xy, t, cfg) if s is None else s
        earlier = None if s is None or (s, t) in skip else slices(s)
        if earlier is None or s is None:
            return None
        res, ok, reason = verify_slice_closure(
            scan, earlier, se2.inverse(poses[s]) @ poses[t], cfg, icp_cfg, search(key(t))
        )
        log.info("loop closure %d -> %d: %s (%s)", s, t, "accepted" if ok else "rejected", reason)
        return LoopClosure(s, t, ok, reason, res.T, res.information)

    return closures_along(count, closure_for, cfg.loop.candidates, progress, phase)
