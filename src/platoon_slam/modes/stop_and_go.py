"""The stop-and-go 3D mode: a sequence of whole 3D scans with initial pose estimates (3DTK
files, e.g. hannover1), registered scan to scan with the 6-DoF graph's point-to-plane ICP
(registration/icp3d.py) seeded by the initial poses, and the registrations and the initial
poses' steps fused in a Pose3 graph (GTSAM), the initial steps as weak priors (they are 2D
odometry-like estimates: the scans decide roll, pitch and height).

Loops are closed in the plane (graph/plane_closures.py: the single-robot mode's back end on
each scan's vertical structure, the chain's steps with the covariance the 3D factors give).
Each accepted closure is lifted to 3D (height and tilt from the chain), refined by the scans'
point-to-plane ICP and, if it settles near the plane's, added to the Pose3 graph under a Huber
kernel; the graph is solved again from the plane's solution.

Map consistency, without ground truth: each scan's point-to-plane residual against the
previous scan's surfaces, and against an earlier pass's scan where the path returns, with the
final poses, the chain's and the initial ones.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import gtsam
from gtsam.symbol_shorthand import X  # X(k): the scanner at scan k
import numpy as np

from ..config import MappingConfig, Registration3DConfig, StopAndGoConfig
from ..datasets import Dataset, threedtk
from ..geometry import se3
from ..graph import plane_closures
from ..mapping.point_map import voxel_downsample
from ..progress import Progress, silent
from ..registration.icp3d import Cloud3D, register3d, residuals
from .result import STOP_AND_GO, MapResult

log = logging.getLogger(__name__)


@dataclass
class StopAndGoMap:
    poses: np.ndarray  # (N, 4, 4)
    initial: np.ndarray  # (N, 4, 4)
    used: int  # registrations used
    cloud: np.ndarray
    points: int  # points read, all scans
    consistency: dict  # "initial" / "chain" / "mapped" -> (median |residual| m, matched fraction)
    seconds: float
    closures: list = field(default_factory=list)  # (earlier, later) scan pairs accepted
    candidates: int = 0  # closures judged in the plane
    chain: np.ndarray | None = None  # (N, 4, 4) the poses before loop closure
    revisits: dict = field(default_factory=dict)  # "initial" / "chain" / "mapped" -> as consistency
    revisit_pairs: list = field(default_factory=list)  # (earlier, later) scored in revisits


def _pose3(T: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(T[:3, :3]), T[:3, 3])


def map_scans(scans: list, cfg: StopAndGoConfig = StopAndGoConfig(), progress: Progress = silent) -> StopAndGoMap:
    """``scans``: objects with ``points()`` ((N, 3), scanner frame, m) and ``initial`` (4, 4);
    ``progress`` hears of each phase (scans registered, loops closed, consistency)."""
    started = time.perf_counter()
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    initial = np.array([s.initial for s in scans])
    clouds, local, used, total, steps = _chain(scans, initial, cfg, graph, values, progress)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    progress("optimising the graph", 0, None)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    chain = np.array([result.atPose3(X(k)).matrix() for k in range(len(scans))])
    poses, closures, judged = chain, [], 0
    if cfg.loop_closure and len(scans) > 1:
        poses, closures, judged = _close_loops(graph, local, clouds, chain, steps, cfg, params, progress)
    cloud = voxel_downsample(np.vstack([se3.transform_points(T, p) for T, p in zip(poses, local)]), cfg.map_voxel)
    named = {"initial": initial, "chain": chain, "mapped": poses}
    previous = [(k - 1, k) for k in range(1, len(scans))]
    consistency = _each(named, clouds, previous, cfg, progress, "consistency of the {} poses")
    pairs = revisit_pairs(poses, cfg.plane.submaps.recent_scans, cfg.revisit_radius_m)
    revisits = _each(named, clouds, pairs, cfg, progress, "revisits by the {} poses")
    log.info(
        "%d scans, %d registrations used, %d loop closures (%d judged in the plane); residual %s, revisits %s",
        len(scans),
        used,
        len(closures),
        judged,
        consistency,
        revisits,
    )
    return StopAndGoMap(
        poses,
        initial,
        used,
        cloud,
        total,
        consistency,
        time.perf_counter() - started,
        [(j, k) for j, k, _, _ in closures],
        judged,
        chain,
        revisits,
        pairs,
    )


def _close_loops(graph, local: list, clouds: list, chain: np.ndarray, steps: list, cfg, params, progress):
    """Loops closed in the plane, lifted to 3D and added to ``graph``, solved from the plane's
    solution: (the poses, the closures kept, the closures judged in the plane)."""
    plane = plane_closures.close_in_plane(local, chain, steps, cfg.plane, progress)
    closures = _lifted_closures(plane, clouds, chain, cfg, progress)
    if not closures:
        return chain, closures, len(plane.closures)
    huber = gtsam.noiseModel.mEstimator.Huber.Create(cfg.plane.submaps.huber)  # a pull that does not fade
    for j, k, T, information in closures:
        graph.add(gtsam.BetweenFactorPose3(X(j), X(k), _pose3(T), _robust(cfg, information, huber)))
    progress("optimising with the loop closures", 0, None)
    result = gtsam.LevenbergMarquardtOptimizer(graph, _from_plane(chain, plane.poses), params).optimize()
    poses = np.array([result.atPose3(X(k)).matrix() for k in range(len(chain))])
    return poses, closures, len(plane.closures)


def _robust(cfg: StopAndGoConfig, information: np.ndarray, kernel=None):
    """A registration's noise: its information scaled, under a Cauchy kernel (the chain's) or ``kernel``."""
    info = cfg.information_scale * information + 1e-9 * np.eye(6)
    kernel = kernel or gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.cauchy)
    return gtsam.noiseModel.Robust.Create(kernel, gtsam.noiseModel.Gaussian.Information(info))


def _chain(scans: list, initial: np.ndarray, cfg: StopAndGoConfig, graph, values, progress: Progress):
    """Each scan prepared and registered to the one before, seeded with their initial poses
    (which are also a loose prior on each step, and a level prior if asked); returns the
    prepared scans, each thinned for the map, the registrations used, the points read and each
    step's information (6 x 6, [rotation, translation]: its factors' together)."""
    reg = cfg.registration
    prior = gtsam.noiseModel.Diagonal.Sigmas(
        np.array(
            [math.radians(cfg.prior_sigma_tilt_deg)] * 2
            + [math.radians(cfg.prior_sigma_yaw_deg)]
            + [cfg.prior_sigma_m] * 2
            + [cfg.prior_sigma_z_m]
        )
    )
    graph.add(gtsam.PriorFactorPose3(X(0), _pose3(initial[0]), gtsam.noiseModel.Constrained.All(6)))
    # Position and heading free: the level prior says nothing about them. (Its rotation error is
    # taken from the initial heading, so a heading far from that one turns and scales the tilt
    # it sees: by 5 % at 60 degrees. GTSAM's attitude factor is not in its Python wrapper.)
    free = 1e4
    level = gtsam.noiseModel.Diagonal.Sigmas(np.array([math.radians(cfg.level_sigma_deg or 1.0)] * 2 + [free] * 4))
    prior_information = np.diag(1.0 / prior.sigmas() ** 2)
    clouds, local, used, total, steps = [], [], 0, 0, []
    for k, scan in enumerate(scans):
        points = scan.points()
        total += len(points)
        local.append(voxel_downsample(points, cfg.map_voxel))
        clouds.append(Cloud3D.prepare(points, reg, workers=-1))
        values.insert(X(k), _pose3(initial[k]))
        if cfg.level_sigma_deg is not None:
            graph.add(gtsam.PriorFactorPose3(X(k), _pose3(se3.heading_frame(initial[k])), level))
        if k:
            seed = se3.inverse(initial[k - 1]) @ initial[k]
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), _pose3(seed), prior))
            steps.append(prior_information)
            res = register3d(clouds[k], clouds[k - 1], seed, reg)
            if res.usable(seed, reg):
                graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), _pose3(res.T), _robust(cfg, res.information)))
                steps[-1] = steps[-1] + cfg.information_scale * res.information
                used += 1
            else:
                moved_m, moved_deg = res.correction(seed)
                log.info(
                    "scan %d: registration not used (fitness %.2f, correction %.2f m %.1f deg)",
                    k,
                    res.fitness,
                    moved_m,
                    moved_deg,
                )
        progress("registering scans", k + 1, len(scans))
    return clouds, local, used, total, steps


def _lifted_closures(plane, clouds: list, chain: np.ndarray, cfg: StopAndGoConfig, progress: Progress) -> list:
    """(earlier, later, T_earlier_later, information) of each closure the plane accepted whose
    3D registration, seeded with it (height and tilt from the chain), settles within
    ``plane.agree`` of it in the plane."""
    reg, (agree_m, agree_deg) = cfg.registration, cfg.plane.agree
    accepted = plane_closures.accepted_pairs(plane)
    out = []
    for n, closure in enumerate(accepted):
        j, k = closure.earlier, closure.later
        seed = plane_closures.seed(closure, chain[j], chain[k])
        res = register3d(clouds[k], clouds[j], seed, reg)
        moved_m, moved_deg = plane_closures.planar_move(seed, res.T)
        ok = res.settled(reg) and moved_m <= agree_m and moved_deg <= agree_deg
        log.info(
            "loop closure %d -> %d in 3D: %s (fitness %.2f, moved %.2f m %.1f deg from the plane's)",
            j,
            k,
            "kept" if ok else "dropped",
            res.fitness,
            moved_m,
            moved_deg,
        )
        if ok:
            out.append((j, k, res.T, res.information))
        progress("loop closures in 3D", n + 1, len(accepted), f"{len(out)} kept")
    return out


def _from_plane(chain: np.ndarray, plane: np.ndarray) -> gtsam.Values:
    """The chain's poses moved to the plane's solution in x, y and heading (height and tilt kept)."""
    values = gtsam.Values()
    for k, (T, P) in enumerate(zip(chain, plane)):
        values.insert(X(k), _pose3(se3.from_planar(P, T[2, 3]) @ se3.tilt(T)))
    return values


def revisit_pairs(poses: np.ndarray, separation: int, radius: float) -> list:
    """(earlier, later) for each scan with an earlier one at least ``separation`` scans back within
    ``radius`` (m) of it by ``poses``: the nearest such."""
    xyz, pairs = poses[:, :3, 3], []
    for k in range(separation, len(poses)):
        d = np.linalg.norm(xyz[: k - separation + 1] - xyz[k], axis=1)
        if d.min() <= radius:
            pairs.append((int(np.argmin(d)), k))
    return pairs


def _each(named: dict, clouds: list, pairs: list, cfg: StopAndGoConfig, progress: Progress, phase: str) -> dict:
    """_consistency of each named pose set; a set that is another's (no loop closed: the mapped
    poses are the chain's) is not scored twice."""
    figures: dict = {}
    scored: list[tuple[np.ndarray, tuple[float, float]]] = []  # (poses, figure) of each distinct pose set
    for name, P in named.items():
        figure = next((f for Q, f in scored if Q is P), None)
        if figure is None:
            gate = cfg.consistency_gate_m
            figure = _consistency(clouds, P, pairs, cfg.registration, gate, progress, phase.format(name))
            scored.append((P, figure))
        figures[name] = figure
    return figures


def _consistency(
    clouds: list,
    poses: np.ndarray,
    pairs: list,
    reg: Registration3DConfig,
    gate: float,
    progress: Progress = silent,
    phase: str = "consistency",
) -> tuple[float, float]:
    """Median |point-to-plane residual| (m) of each pair's later scan against its earlier one, and
    the fraction of its points within ``gate`` of a surface there (nan, 0 without pairs)."""
    errors, matched, total = [], 0, 0
    for n, (j, k) in enumerate(pairs):
        progress(phase, n + 1, len(pairs))
        e, ok = residuals(
            clouds[k],
            clouds[j],
            se3.inverse(poses[j]) @ poses[k],
            gate,
            math.cos(math.radians(reg.max_normal_angle_deg)),
        )
        errors.append(np.abs(e))
        matched, total = matched + int(ok.sum()), total + len(ok)
    if not errors:
        return float("nan"), 0.0
    return float(np.median(np.concatenate(errors))), matched / max(total, 1)


def run(dataset: Dataset, cfg: MappingConfig, progress: Progress = silent) -> MapResult:
    """Map a folder of 3DTK scans with ``cfg.stop_and_go``."""
    scans = threedtk.scans(dataset.path)
    return MapResult(dataset, STOP_AND_GO, map_scans(scans, cfg.stop_and_go, progress), scans)
