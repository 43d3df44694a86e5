"""The single-robot 2D back-end, closing loops as the run goes.

The registration chain (its factors and poses) is fed to iSAM2 scan by scan. Each scan is then
searched against the finished submaps near its current estimate (mapping/submaps.py), over 3σ
of its pose's marginal (bounded by ``submaps.window_m`` and ``window_deg``; where 3σ passes that
bound, a long way since the last closure, every few scans over 3σ within ``wide_window_m`` and
``wide_window_deg`` on coarse grids first, against the nearest submaps and those whose scans
look like it, whose best pose is then searched again on the fine one within the narrowest
window and verified as any other), and an accepted
closure (graph/closures2d.py) goes into iSAM2 at once under a Huber kernel, whose pull does not
fade with the error: the drift at a loop is only the drift since the last closure, and the next
search starts from the corrected estimate. At the end one batch solve by graduated
non-convexity (GNC, truncated least squares; Yang et al. 2020) with the chain's factors as
known inliers weighs the closures against each other, and a closure still further than
``submaps.max_residual`` from the solution is dropped.
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from dataclasses import dataclass, replace

import gtsam
from gtsam.symbol_shorthand import X  # X(k): the robot at scan k
import numpy as np

from ..config import ScanMappingConfig, SubmapConfig
from ..errors import PlatoonSlamError
from ..geometry import se2
from ..mapping import submaps as submap_of
from ..mapping.point_map import voxel_downsample
from ..registration import correlative2d
from ..progress import Progress, silent
from .closures2d import Closure, search
from .platoon_graph import _matrix, _pose

log = logging.getLogger(__name__)
GRIDS_KEPT = 24  # submap grids kept built (the nearest are searched again and again)
RESOLVES = 3  # the final solve's rounds of dropping closures too far from it
PENDING = "no second wide match agreed; "  # the reason of a wide closure not (yet) confirmed


@dataclass
class SlamResult:
    poses: np.ndarray  # (N, 3, 3)
    closures: list  # every Closure judged, accepted or not


class ScanSlam:
    """``scans`` (points, robot frame), ``chain`` (their poses from the registration chain) and
    ``factors`` (the chain's: a prior on X(0), registrations, odometry)."""

    def __init__(self, scans: list, chain: list, factors, cfg: ScanMappingConfig):
        self.scans, self.chain, self.cfg = scans, chain, cfg
        self.looks = np.array([_look(s, cfg.max_range) for s in scans])  # what each place looks like
        self.by_node: list[list] = [[] for _ in scans]
        for i in range(factors.size()):
            factor = factors.at(i)
            self.by_node[max(gtsam.Symbol(key).index() for key in factor.keys())].append(factor)
        self.chain_factors = factors
        params = gtsam.ISAM2Params()
        params.relinearizeSkip = 1
        params.setFactorization("QR")  # Cholesky gives up on a kilometre of corridor (infinite-corridor, scan 1705)
        self.isam = gtsam.ISAM2(params)
        self.submaps: list = []
        self.grids: OrderedDict = OrderedDict()
        self.closures: list[Closure] = []
        self.pending: list[int] = []  # indices in closures of wide closures awaiting a second

    def run(self, progress: Progress = silent) -> SlamResult:
        phase = "closing loops as it goes (scans)"
        for k in range(len(self.scans)):
            try:
                self._step(k)
            except RuntimeError as err:  # GTSAM's: an ill-posed system
                first = (str(err).strip().splitlines() or [type(err).__name__])[0]
                raise PlatoonSlamError(f"scan {k}: the pose graph is ill-posed ({first})") from None
            progress(phase, k + 1, len(self.scans), f"{sum(c.accepted for c in self.closures)} closed")
        progress("optimising with the loop closures", 0, None)
        poses, closures = self._final_solve()
        return SlamResult(poses, closures)

    def _step(self, k: int) -> None:
        self._add_scan(k)
        done = submap_of.finished_by(k, self.cfg.submaps.scans)
        if done is not None:
            self.submaps.append(submap_of.make(done, self.cfg.submaps.scans, self.chain))
        if k % self.cfg.submaps.every == 0:
            self._close(k)

    def _add_scan(self, k: int) -> None:
        values = gtsam.Values()
        if k == 0:
            values.insert(X(0), _pose(self.chain[0]))
        else:
            step = se2.inverse(self.chain[k - 1]) @ self.chain[k]
            values.insert(X(k), _pose(self._estimate(k - 1) @ step))
        graph = gtsam.NonlinearFactorGraph()
        for factor in self.by_node[k]:
            graph.add(factor)
        self.isam.update(graph, values)

    def _close(self, k: int) -> None:
        """Search scan k against the nearest eligible submaps; accepted closures into iSAM2."""
        sub = self.cfg.submaps
        reach = self._reach(k)
        here = self._estimate(k)
        wide = reach[0] > sub.window_m[1] and k % sub.wide_every == 0
        window = _window(sub, reach, wide)
        coarse = voxel_downsample(self.scans[k], sub.wide_resolution) if wide else None  # once, for every submap
        found = []
        for submap in self._candidates(k, here, window[0], sub.wide_submaps if wide else sub.max_submaps, wide):
            seed = se2.inverse(self._estimate(submap.anchor)) @ here
            closure = (
                self._wide_match(k, coarse, submap, seed, window)
                if coarse is not None
                else self._match(k, submap, seed, window)
            )
            if closure is not None:
                found.append(closure)
        found, confirmed = self._confirmed(k, found, _window(sub, reach, False)) if wide else (found, [])
        self.closures += found
        accepted = gtsam.NonlinearFactorGraph()
        for closure in confirmed + [c for c in found if c.accepted]:
            accepted.add(self._factor(closure, robust=True))
        if accepted.size():
            self.isam.update(accepted, gtsam.Values())
            self.isam.update()

    def _match(self, k: int, submap, seed: np.ndarray, window: tuple[float, float]) -> Closure | None:
        """Scan k searched and verified against ``submap`` within ``window`` of ``seed`` (the scan
        in the submap's anchor frame); None if nothing there scores."""
        grid, target, agreement = self._grid(submap)
        found = search(grid, target, self.scans[k], seed, window, self.cfg)
        if found is None:
            return None
        ok, reason, T, covariance, score = found
        member = submap.nearest_agreeing(T[:2, 2], agreement, self.cfg.submaps.anchor_agreement)
        T = se2.inverse(submap.poses[member]) @ T  # from that scan
        return Closure(submap.index, submap.nodes[member], k, ok, reason, T, covariance, score, window)

    def _wide_match(
        self, k: int, points: np.ndarray, submap, seed: np.ndarray, window: tuple[float, float]
    ) -> Closure | None:
        """The wide search: the best pose of scan k's ``points`` (thinned to the coarse cell) on the
        submap's coarse grid within ``window``, if one peak, then scan k searched and verified as
        any other within the narrowest window about it."""
        sub = self.cfg.submaps
        grid = self._grid(submap, sub.wide_resolution)[0]
        found = correlative2d.match(grid, points, seed, window[0], window[1], sub.min_score, sub.keep)
        if found is None or found.rival:
            return None
        closure = self._match(k, submap, found.T, (sub.window_m[0], math.radians(sub.window_deg[0])))
        return None if closure is None else replace(closure, window=window)

    def _confirmed(self, k: int, found: list, narrow: tuple[float, float]) -> tuple[list, list]:
        """The wide search's closures of scan k: one that moves the scan no further than the usual
        search's window ``narrow`` would have been found by it, and stands; one beyond is accepted
        only once a wide closure of another scan, at most ``wide_confirm_scans`` before, agrees
        with it (a corridor's doors or a row of rooms can fool one search, seldom two from
        different places alike), and is refused, pending, until then. Returns scan k's closures
        as judged and the earlier ones they confirm."""
        self.pending = [i for i in self.pending if k - self.closures[i].later <= self.cfg.submaps.wide_confirm_scans]
        judged: list[Closure] = []
        confirmed: list[Closure] = []
        waiting: list[int] = []
        for closure in found:
            agree = [i for i in self.pending if closure.accepted and self._agree(self.closures[i], closure)]
            for i in agree:
                earlier = self.closures[i]
                self.closures[i] = replace(earlier, accepted=True, reason=earlier.reason.removeprefix(PENDING))
                confirmed.append(self.closures[i])
            self.pending = [i for i in self.pending if i not in agree]
            if closure.accepted and not agree and not self._within(closure, narrow):
                closure = replace(closure, accepted=False, reason=PENDING + closure.reason)
                waiting.append(len(self.closures) + len(judged))  # its index once kept
            judged.append(closure)
        self.pending += waiting
        return judged, confirmed

    def _within(self, closure: Closure, window: tuple[float, float]) -> bool:
        """Whether ``closure`` moves its later scan from its estimate by no more than ``window``."""
        shift = se2.to_xytheta(se2.inverse(self._estimate(closure.later)) @ self._implied(closure))
        return math.hypot(shift[0], shift[1]) <= window[0] and abs(shift[2]) <= window[1]

    def _agree(self, a: Closure, b: Closure) -> bool:
        """Whether closures of two different scans put them where the chain between them does."""
        if a.later == b.later:
            return False
        implied = se2.inverse(self._implied(a)) @ self._implied(b)
        chain = se2.inverse(self._estimate(a.later)) @ self._estimate(b.later)
        error = se2.to_xytheta(se2.inverse(chain) @ implied)
        limit_m, limit_deg = self.cfg.submaps.wide_agree
        return math.hypot(error[0], error[1]) <= limit_m and abs(math.degrees(error[2])) <= limit_deg

    def _implied(self, closure: Closure) -> np.ndarray:
        """Where ``closure`` puts its later scan: from its earlier scan's current estimate."""
        return self._estimate(closure.earlier) @ closure.T

    def _reach(self, k: int) -> tuple[float, float]:
        """3σ of scan k's marginal, position (its widest direction) and heading (m, rad)."""
        try:
            cov = self.isam.marginalCovariance(X(k))
        except RuntimeError:
            return self.cfg.submaps.window_m[1], math.radians(self.cfg.submaps.window_deg[1])
        position = 3 * math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2]).max()), 0.0))
        return position, 3 * math.sqrt(max(float(cov[2, 2]), 0.0))

    def _candidates(self, k: int, here: np.ndarray, reach: float, count: int, wide: bool = False) -> list:
        """The finished submaps clear of the last ``recent_scans`` scans whose scans lie within
        ``reach`` of scan k's estimate, nearest first, at most ``count`` (wide: half by look)."""
        sub = self.cfg.submaps
        near = []
        for submap in self.submaps:
            if submap.nodes[-1] >= k - sub.recent_scans:
                continue
            anchor = self._estimate(submap.anchor)
            centre = se2.transform_points(anchor, submap.centre[None])[0]
            distance = float(np.linalg.norm(centre - here[:2, 2]))
            if distance <= submap.radius + reach:
                near.append((distance, submap))
        ranked = [submap for _, submap in sorted(near, key=lambda pair: pair[0])]
        return _alike(ranked, count, self.looks[k], self.looks) if wide else ranked[:count]

    def _estimate(self, k: int) -> np.ndarray:
        """Scan k's pose in iSAM2's current estimate."""
        return _matrix(self.isam.calculateEstimatePose2(X(k)))

    def _grid(self, submap, resolution: float | None = None):
        """(likelihood grid, ICP points, its scans' agreement) of ``submap``: the fine grid, or the
        coarse one of cell and σ ``resolution`` (no points: nothing is refined on it, nor tied to
        one of its scans); the last few built are kept."""
        key = (submap.index, resolution)
        if key in self.grids:
            self.grids.move_to_end(key)
            return self.grids[key]
        built = _built(submap, self.scans, self.cfg, resolution)
        self.grids[key] = built
        if len(self.grids) > GRIDS_KEPT:
            self.grids.popitem(last=False)
        return built

    def _factor(self, closure: Closure, robust: bool):
        gaussian = gtsam.noiseModel.Gaussian.Covariance(closure.covariance)
        huber = gtsam.noiseModel.mEstimator.Huber.Create(self.cfg.submaps.huber)
        noise = gtsam.noiseModel.Robust.Create(huber, gaussian) if robust else gaussian
        return gtsam.BetweenFactorPose2(X(closure.earlier), X(closure.later), _pose(closure.T), noise)

    def _final_solve(self) -> tuple[np.ndarray, list]:
        """GNC over the chain and the accepted closures (the chain known inliers), then each
        closure's residual checked; those too far are dropped and the rest solved again, until none is
        (at most RESOLVES rounds: then the last ones dropped are solved without a last check)."""
        estimate = self.isam.calculateEstimate()
        accepted = [c for c in self.closures if c.accepted]
        if not accepted:
            return self._poses(estimate), self.closures
        graph = self._with(accepted)
        params = gtsam.GncLMParams()
        params.setKnownInliers(list(range(self.chain_factors.size())))
        params.setLossType(gtsam.GncLossType.TLS)
        optimizer = gtsam.GncLMOptimizer(graph, estimate, params)
        result = optimizer.optimize()
        weights = np.asarray(optimizer.getWeights())[self.chain_factors.size() :]
        limits = self.cfg.submaps.max_residual
        judged, solved = _judged(accepted, weights, result, limits), len(accepted)
        for _ in range(RESOLVES):  # a closure dropped moves the rest: judged again until none is
            kept = [c for c in judged if c.accepted]
            if len(kept) == solved:
                break
            result = gtsam.LevenbergMarquardtOptimizer(self._with(kept), result).optimize()
            again, solved = iter(_judged(kept, np.ones(len(kept)), result, limits)), len(kept)
            judged = [next(again) if c.accepted else c for c in judged]
        kept = [c for c in judged if c.accepted]
        if len(kept) < solved:
            result = gtsam.LevenbergMarquardtOptimizer(self._with(kept), result).optimize()
        others = [c for c in self.closures if not c.accepted]
        return self._poses(result), others + judged

    def _with(self, closures: list):
        """The chain's factors and ``closures`` (without a kernel: the solve weighs them)."""
        graph = gtsam.NonlinearFactorGraph(self.chain_factors)
        for closure in closures:
            graph.add(self._factor(closure, robust=False))
        return graph

    def _poses(self, values) -> np.ndarray:
        return np.array([_matrix(values.atPose2(X(k))) for k in range(len(self.scans))])


def _judged(accepted: list, weights: np.ndarray, result, limits: tuple[float, float]) -> list:
    """``accepted`` as judged by the solve ``result``: refused where GNC's weight fell below a half
    or the closure lies further than ``limits`` (m, degrees) from the solution."""
    limit_m, limit_deg = limits
    judged = []
    for closure, weight in zip(accepted, weights):
        a, b = _matrix(result.atPose2(X(closure.earlier))), _matrix(result.atPose2(X(closure.later)))
        error = se2.to_xytheta(se2.inverse(closure.T) @ se2.inverse(a) @ b)
        moved, turned = math.hypot(error[0], error[1]), abs(math.degrees(error[2]))
        if weight < 0.5:
            judged.append(replace(closure, accepted=False, reason="inconsistent with the other closures (GNC)"))
        elif moved > limit_m or turned > limit_deg:
            reason = f"{moved:.2f} m, {turned:.1f} deg from the solution"
            judged.append(replace(closure, accepted=False, reason=reason))
        else:
            judged.append(closure)
    return judged


def _built(submap, scans: list, cfg: ScanMappingConfig, resolution: float | None) -> tuple:
    """ScanSlam._grid's, built."""
    sub = cfg.submaps
    cell, sigma = (sub.resolution, sub.sigma) if resolution is None else (resolution, resolution)
    fine = resolution is None
    return (
        submap.grid(scans, cell, sigma, sub.levels),
        submap.points(scans, cfg.map_voxel) if fine else None,
        submap.agreement(scans, cell) if fine else None,
    )


def _look(points: np.ndarray, max_range: float, bins: int = 20) -> np.ndarray:
    """A scan's ranges as a histogram, summing to 1: what a place looks like whichever way the
    chain believes the robot stands there (a chain turned 35° puts the submaps it revisits tens
    of metres from its estimate, not among the nearest; freiburg-campus, docs/real-data.md)."""
    counts, _ = np.histogram(np.linalg.norm(points, axis=1), bins=bins, range=(0.0, max_range))
    return counts / max(int(counts.sum()), 1)


def _alike(ranked: list, count: int, look: np.ndarray, looks: np.ndarray) -> list:
    """The first half of ``count`` of ``ranked`` (the nearest), then those of the rest whose
    scans look most like ``look`` (the L1 distance of the histograms, the closest scan's)."""
    nearest, others = ranked[: count // 2], ranked[count // 2 :]
    unlike = [float(np.abs(looks[list(submap.nodes)] - look).sum(axis=1).min()) for submap in others]
    return nearest + [others[i] for i in np.argsort(unlike, kind="stable")[: count - len(nearest)]]


def _window(sub: SubmapConfig, reach: tuple[float, float], wide: bool) -> tuple[float, float]:
    """``reach`` (m, rad) within the search's bounds, the wide search's if ``wide``."""
    top_m, top_deg = (sub.wide_window_m, sub.wide_window_deg) if wide else (sub.window_m[1], sub.window_deg[1])
    return (
        float(np.clip(reach[0], sub.window_m[0], top_m)),
        float(np.clip(reach[1], math.radians(sub.window_deg[0]), math.radians(top_deg))),
    )
