"""The stop-and-go 3D mode: a sequence of whole 3D scans with initial pose estimates (3DTK
files, e.g. hannover1), registered scan to scan with the 6-DoF graph's point-to-plane ICP
(registration/icp3d.py) seeded by the initial poses, and the registrations and the initial
poses' steps fused in a Pose3 graph (GTSAM), the initial steps as weak priors (they are 2D
odometry-like estimates: the scans decide roll, pitch and height).

Map consistency, without ground truth: each scan's point-to-plane residual against the
previous scan's surfaces, with the final poses and with the initial ones.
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
from ..geometry import rotations, se3
from ..graph.platoon_graph import conditioning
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
    consistency: dict  # "initial" / "mapped" -> (median |residual| m, matched fraction)
    seconds: float
    closures: list = field(default_factory=list)  # (earlier, later) scan pairs accepted
    candidates: int = 0


def _level(T: np.ndarray) -> np.ndarray:
    """T with its roll and pitch removed (its heading kept)."""
    yaw = math.atan2(T[1, 0], T[0, 0])
    return se3.from_rt(rotations.rot_z(yaw), T[:3, 3])


def _pose3(T: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(T[:3, :3]), T[:3, 3])


def map_scans(scans: list, cfg: StopAndGoConfig = StopAndGoConfig(), progress: Progress = silent) -> StopAndGoMap:
    """``scans``: objects with ``points()`` ((N, 3), scanner frame, m) and ``initial`` (4, 4);
    ``progress`` hears of each phase (scans registered, loop candidates, consistency)."""
    started = time.perf_counter()
    reg = cfg.registration
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    initial = np.array([s.initial for s in scans])
    clouds, local, used, total = _chain(scans, initial, cfg, graph, values, progress)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    progress("optimising the graph", 0, None)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    poses = np.array([result.atPose3(X(k)).matrix() for k in range(len(scans))])
    closures = _loop_closures(clouds, poses, cfg, progress) if cfg.loop_closure else []
    for j, k, T, info in (c for c in closures if c[2] is not None):
        graph.add(gtsam.BetweenFactorPose3(X(j), X(k), _pose3(T), _robust(cfg, info)))
    if any(c[2] is not None for c in closures):
        progress("optimising with the loop closures", 0, None)
        result = gtsam.LevenbergMarquardtOptimizer(graph, result, params).optimize()
        poses = np.array([result.atPose3(X(k)).matrix() for k in range(len(scans))])
    cloud = voxel_downsample(np.vstack([se3.transform_points(T, p) for T, p in zip(poses, local)]), cfg.map_voxel)
    consistency = {
        name: _consistency(clouds, P, reg, cfg.consistency_gate_m, progress, f"consistency of the {name} poses")
        for name, P in (("initial", initial), ("mapped", poses))
    }
    accepted = sum(c[2] is not None for c in closures)
    log.info(
        "%d scans, %d registrations used, %d of %d loop closures; residual %s",
        len(scans),
        used,
        accepted,
        len(closures),
        consistency,
    )
    return StopAndGoMap(
        poses,
        initial,
        used,
        cloud,
        total,
        consistency,
        time.perf_counter() - started,
        [(j, k) for j, k, T, _ in closures if T is not None],
        len(closures),
    )


def _robust(cfg: StopAndGoConfig, information: np.ndarray):
    info = cfg.information_scale * information + 1e-9 * np.eye(6)
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.cauchy), gtsam.noiseModel.Gaussian.Information(info)
    )


def _chain(scans: list, initial: np.ndarray, cfg: StopAndGoConfig, graph, values, progress: Progress):
    """Each scan prepared and registered to the one before, seeded with their initial poses
    (which are also a loose prior on each step, and a level prior if asked); returns the
    prepared scans, each thinned for the map, the registrations used and the points read."""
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
    clouds, local, used, total = [], [], 0, 0
    for k, scan in enumerate(scans):
        points = scan.points()
        total += len(points)
        local.append(voxel_downsample(points, cfg.map_voxel))
        clouds.append(Cloud3D.prepare(points, reg, workers=-1))
        values.insert(X(k), _pose3(initial[k]))
        if cfg.level_sigma_deg is not None:
            graph.add(gtsam.PriorFactorPose3(X(k), _pose3(_level(initial[k])), level))
        if k:
            seed = se3.inverse(initial[k - 1]) @ initial[k]
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), _pose3(seed), prior))
            res = register3d(clouds[k], clouds[k - 1], seed, reg)
            if res.usable(seed, reg):
                graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), _pose3(res.T), _robust(cfg, res.information)))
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
    return clouds, local, used, total


def _loop_closures(clouds: list, poses: np.ndarray, cfg: StopAndGoConfig, progress: Progress = silent) -> list:
    """(earlier, later, T_earlier_later or None if refused, information) for each candidate."""
    reg = cfg.registration.model_copy(update={"max_distance": max(cfg.registration.max_distance, 1.0)})
    xyz, out = poses[:, :3, 3], list[tuple]()
    for k in range(cfg.loop_min_separation, len(clouds), 2):
        progress(
            "closing loops (scans checked)",
            k - cfg.loop_min_separation,
            len(clouds) - cfg.loop_min_separation,
            f"{sum(c[2] is not None for c in out)} closed",
        )
        earlier = np.arange(k - cfg.loop_min_separation + 1)
        d = np.linalg.norm(xyz[earlier] - xyz[k], axis=1)
        if d.min() > cfg.loop_radius_m:
            continue
        j = int(earlier[np.argmin(d)])
        seed = se3.inverse(poses[j]) @ poses[k]
        res = register3d(clouds[k], clouds[j], seed, reg)
        moved_m, moved_deg = res.correction(seed)
        ok = (
            res.settled(reg)
            and res.fitness >= cfg.loop_min_fitness
            and res.rmse <= cfg.loop_max_rmse_m
            and moved_m <= cfg.loop_max_correction_m
            and moved_deg <= cfg.loop_max_correction_deg
            and conditioning(res.information[3:, 3:]) >= cfg.loop_min_conditioning
        )
        log.info(
            "loop closure %d -> %d: %s (fitness %.2f, rmse %.3f m, moved %.2f m %.1f deg)",
            j,
            k,
            "accepted" if ok else "refused",
            res.fitness,
            res.rmse,
            moved_m,
            moved_deg,
        )
        out.append((j, k, res.T if ok else None, res.information))
    return out


def _consistency(
    clouds: list,
    poses: np.ndarray,
    reg: Registration3DConfig,
    gate: float,
    progress: Progress = silent,
    phase: str = "consistency",
) -> tuple[float, float]:
    """Median |point-to-plane residual| (m) of each scan against the previous one, and the
    fraction of its points within ``gate`` of a surface there."""
    errors, matched, total = [], 0, 0
    for k in range(1, len(clouds)):
        progress(phase, k, len(clouds) - 1)
        e, ok = residuals(
            clouds[k],
            clouds[k - 1],
            se3.inverse(poses[k - 1]) @ poses[k],
            gate,
            math.cos(math.radians(reg.max_normal_angle_deg)),
        )
        errors.append(np.abs(e))
        matched, total = matched + int(ok.sum()), total + len(ok)
    return float(np.median(np.concatenate(errors))), matched / max(total, 1)


def run(dataset: Dataset, cfg: MappingConfig, progress: Progress = silent) -> MapResult:
    """Map a folder of 3DTK scans with ``cfg.stop_and_go``."""
    scans = threedtk.scans(dataset.path)
    return MapResult(dataset, STOP_AND_GO, map_scans(scans, cfg.stop_and_go, progress), scans)
