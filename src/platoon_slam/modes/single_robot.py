"""The single-robot 2D mode: one robot's laser scans and wheel odometry (CARMEN or URG-04LX
logs), a registration chain and a submap back-end that closes loops as it goes.

The chain: wheel odometry between consecutive scans, its systematic error as ICP measured it
so far taken out (modes/wheel_drift.py), is a robust between factor whose sigma grows with
the step; each scan is registered to the last few scans (its local map) by an
exhaustive search on a coarse grid around the odometry's step, then point-to-line ICP
(registration/correlative2d.py, registration/icp2d.py), searched again wider where ICP fails
or fits far worse than the steps before; the result is a robust between factor with ICP's own
information. The back-end (graph/scan_slam.py) matches every scan against the finished
submaps near it and closes the loops it verifies as the run goes, then solves once more.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import gtsam
from gtsam.symbol_shorthand import X  # X(k): the robot at scan k
import numpy as np

from ..config import MappingConfig, ScanMappingConfig
from ..datasets import Dataset
from ..errors import RecordingError
from ..geometry import se2
from ..graph import platoon_graph as pg
from ..mapping.point_map import voxel_downsample
from ..progress import Progress, silent
from ..mapping import likelihood_grid
from ..registration import correlative2d
from ..registration.icp2d import icp2d, local_information, usable
from ..graph.scan_slam import ScanSlam
from .result import SINGLE_ROBOT, MapResult
from .wheel_drift import WheelDrift

log = logging.getLogger(__name__)


@dataclass
class ScanMap:
    poses: np.ndarray  # (N, 3, 3) SE(2), the first at the first scan's odometry
    stamps: np.ndarray  # the scans', as the log gives them (nanoseconds for CARMEN and URG-04LX logs)
    cloud: np.ndarray  # (M, 3), z = 0
    icp_used: int
    closures: list = field(default_factory=list)  # graph.closures2d.Closure, accepted or not
    seconds: float = 0.0
    odometry_scale: tuple = (1.0, 1.0)  # forward, turning (odometry_scale), after the wheels' drift taken out
    wheels: tuple = (1.0, 0.0)  # their error at the end (WheelDrift): step scale, heading drift (rad/m)


def _odometry_noise(delta: np.ndarray, cfg: ScanMappingConfig):
    x, y, th = se2.to_xytheta(delta)
    return pg.odometry_noise(
        math.hypot(x, y), th, cfg.odometry_sigma_fraction, cfg.odometry_sigma_m, math.radians(cfg.odometry_sigma_deg)
    )


def _local_map(scans: list[np.ndarray], poses: list[np.ndarray], k: int, count: int) -> np.ndarray:
    """The last ``count`` scans before k, in scan k-1's frame."""
    ref = se2.inverse(poses[k - 1])
    return np.vstack([se2.transform_points(ref @ poses[j], scans[j]) for j in range(max(0, k - count), k)])


def odometry_scale(odometry_steps: list, icp_steps: list, min_steps: int = 20) -> tuple[float, float]:
    """Least-squares factors that scale the odometry's forward and turning steps onto ICP's,
    over the steps with both (1.0 where fewer than ``min_steps`` moved): wheel radius and
    effective axle length are rarely what the spec sheet says (skid, tyre wear)."""
    pairs = [
        (se2.to_xytheta(o), se2.to_xytheta(i))
        for o, i in zip(odometry_steps, icp_steps)
        if o is not None and i is not None
    ]
    if not pairs:
        return 1.0, 1.0
    odo, icp = (np.array(p) for p in zip(*pairs))

    def fit(a: np.ndarray, b: np.ndarray, moved: np.ndarray) -> float:
        return float(np.dot(a[moved], b[moved]) / np.dot(a[moved], a[moved])) if moved.sum() >= min_steps else 1.0

    return fit(odo[:, 0], icp[:, 0], np.abs(odo[:, 0]) > 0.01), fit(
        odo[:, 2], icp[:, 2], np.abs(odo[:, 2]) > math.radians(0.5)
    )


def _scaled(delta: np.ndarray, scale: tuple[float, float]) -> np.ndarray:
    x, y, th = se2.to_xytheta(delta)
    return se2.from_xytheta(scale[0] * x, scale[0] * y, scale[1] * th)


def map_scans(
    scans: list[np.ndarray],
    odometry: list[Optional[np.ndarray]],
    stamps: np.ndarray,
    cfg: ScanMappingConfig = ScanMappingConfig(),
    progress: Progress = silent,
    calibrate: bool = False,
) -> ScanMap:
    """``scans``: points (N_k, 2) in the robot frame; ``odometry``: each scan's wheel-odometry
    pose [x, y, theta] (None where the log has none: the step is then ICP's alone);
    ``calibrate``: scale the odometry onto ICP first (ScanLog.nominal_odometry); ``progress``
    hears of each phase: the scans registered, the scans searched for closures, the last solve."""
    started = time.perf_counter()
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    odometry_steps, icp_steps, wheels = _chain(scans, odometry, cfg, graph, values, progress)
    scale = odometry_scale(odometry_steps, icp_steps) if calibrate and cfg.calibrate_odometry else (1.0, 1.0)
    log.info("odometry scaled by %.3f forward, %.3f turning to agree with ICP", *scale)
    for k, step in enumerate(odometry_steps, start=1):
        if step is not None:
            delta = _scaled(step, scale)
            noise = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(cfg.odometry_huber), _odometry_noise(delta, cfg)
            )
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), pg._pose(delta), noise))
    chain = [pg._matrix(values.atPose2(X(k))) for k in range(len(scans))]
    slam = ScanSlam(scans, chain, graph, cfg).run(progress) if cfg.graph.loop.enabled else None
    final = slam.poses if slam is not None else np.array(chain)
    closures = slam.closures if slam is not None else []
    progress("building the map", 0, None)
    cloud = voxel_downsample(
        np.vstack([np.column_stack([se2.transform_points(T, s), np.zeros(len(s))]) for T, s in zip(final, scans)]),
        cfg.map_voxel,
    )
    icp_used = sum(t is not None for t in icp_steps)
    log.info(
        "%d scans: ICP used on %d steps, %d of %d loop closures accepted",
        len(scans),
        icp_used,
        sum(c.accepted for c in closures),
        len(closures),
    )
    return ScanMap(
        final,
        np.asarray(stamps),
        cloud,
        icp_used,
        closures,
        time.perf_counter() - started,
        scale,
        (wheels.scale, wheels.drift_per_m),
    )


def _chain(
    scans: list[np.ndarray],
    odometry: list[Optional[np.ndarray]],
    cfg: ScanMappingConfig,
    graph,
    values,
    progress: Progress,
) -> tuple[list[Optional[np.ndarray]], list[Optional[np.ndarray]], WheelDrift]:
    """Each scan registered to the local map of the scans before it, seeded with the wheels'
    step, their systematic error so far taken out (wheel_drift.py): the ICP factors (the
    odometry's are added once it is scaled) and the initial values. Returns the odometry steps
    (corrected), the ICP steps used (None where absent or refused) and the wheels' error as
    last fitted."""
    first = se2.from_xytheta(*odometry[0]) if odometry[0] is not None else np.eye(3)
    poses = [first]
    graph.add(gtsam.PriorFactorPose2(X(0), pg._pose(first), gtsam.noiseModel.Constrained.All(3)))
    values.insert(X(0), pg._pose(first))
    odometry_steps: list[Optional[np.ndarray]] = []  # per step k-1 -> k; None where absent or refused
    icp_steps: list[Optional[np.ndarray]] = []
    step_rmse: list[float] = []  # of the ICP steps used
    drift = WheelDrift(cfg.wheel_drift_steps)
    for k in range(1, len(scans)):
        before, now = odometry[k - 1], odometry[k]
        have_odometry = before is not None and now is not None
        delta = (
            se2.inverse(se2.from_xytheta(*before)) @ se2.from_xytheta(*now)
            if before is not None and now is not None
            else np.eye(3)
        )
        wheels = drift.corrected(delta) if have_odometry else delta
        odometry_steps.append(wheels if have_odometry else None)
        local = _local_map(scans, poses, k, cfg.local_map_scans)
        res, used = _registered(scans[k], local, wheels, cfg, step_rmse)
        icp_steps.append(res.T if used else None)
        if used and have_odometry and cfg.wheel_drift_steps:
            drift.add(delta, res.T)
        if used:
            step_rmse.append(res.rmse)
            noise = _step_noise(res, cfg)
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), pg._pose(res.T), noise))
        else:
            moved = se2.to_xytheta(se2.inverse(wheels) @ res.T)
            log.info(
                "scan %d: ICP not used (converged=%s, fitness=%.2f, moved %.2f m)",
                k,
                res.converged,
                res.fitness,
                math.hypot(moved[0], moved[1]),
            )
        step = res.T if used else wheels
        graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), pg._pose(step), _tie(step, cfg)))
        poses.append(poses[-1] @ step)
        values.insert(X(k), pg._pose(poses[-1]))
        progress("registering scans", k + 1, len(scans))
    log.info(
        "the wheels at the end, against ICP: steps %.3f times as long, heading drifting %.2f°/m",
        drift.scale,
        math.degrees(drift.drift_per_m),
    )
    return odometry_steps, icp_steps, drift


def _step_noise(res, cfg: ScanMappingConfig):
    """A registered step's noise: ICP's information in the scan's frame, deflated, with
    ``step_sigma_floor`` added to its σ, under the Cauchy kernel."""
    floor = pg.sigma_floor([cfg.step_sigma_floor[0], cfg.step_sigma_floor[0], math.radians(cfg.step_sigma_floor[1])])
    return pg.robust_noise(local_information(res), cfg.graph.icp_information_scale, cfg.graph.icp_cauchy, floor)


def _tie(step: np.ndarray, cfg: ScanMappingConfig):
    """A weak factor on the step the chain took, without a kernel: the step is good to the
    correction ICP may make (max_correction), so wherever the robust factors all let go (a
    closure moving the scans far from their registrations, a corridor's axis, a log without
    odometry), every scan stays tied to the one before and the graph well posed."""
    sigmas = np.array([cfg.icp.max_correction, cfg.icp.max_correction, math.radians(cfg.icp.max_correction_deg)])
    return gtsam.noiseModel.Diagonal.Sigmas(sigmas)


def _registered(scan: np.ndarray, local: np.ndarray, delta: np.ndarray, cfg: ScanMappingConfig, step_rmse: list[float]):
    """ICP of a scan to its local map from the searched step; where it is refused, or fits far
    worse than the steps before (``rescue_rmse_factor`` times their median RMSE: a wrong minimum),
    searched again over the wide ``step_rescue`` window, and that fit kept if the first was refused
    or it fits at least twice as well. (result, usable)"""
    grids = _LocalGrids(local, delta, cfg)
    seed = grids.searched(scan, cfg.step_search, nearest=True)
    res = icp2d(scan, local, seed, cfg.icp)
    typical = float(np.median(step_rmse[-50:])) if len(step_rmse) >= 5 else np.inf
    fits = res.rmse <= cfg.rescue_rmse_factor * typical
    used = usable(res, seed, cfg.icp, settled=res.converged or fits)  # still creeping, but it fits as well as any
    if used and fits:
        return res, used
    seed = grids.searched(scan, cfg.step_rescue, nearest=False)
    again = icp2d(scan, local, seed, cfg.icp)
    # a registration the odometry did not expect must fit clearly better than the one it did
    # (a crossing of corridors fits as well turned by 90°)
    if usable(again, seed, cfg.icp) and (not used or again.rmse < 0.5 * res.rmse):
        return again, True
    return res, used


class _LocalGrids:
    """Coarse grids of a scan's local map round the wheels' step, one per cell size, each built
    when a search first needs it: the wide re-search reuses the first search's grid."""

    def __init__(self, local: np.ndarray, delta: np.ndarray, cfg: ScanMappingConfig):
        self.near = local[np.linalg.norm(local - delta[:2, 2], axis=1) < cfg.step_search_range]
        self.delta, self.cfg = delta, cfg
        self.built: dict[float, likelihood_grid.LikelihoodGrid] = {}

    def searched(self, scan: np.ndarray, reach: tuple, nearest: bool) -> np.ndarray:
        """ICP's seed for the scan: the wheels' step, moved to the best pose the exhaustive search
        finds on the grid within ``reach`` (m, degrees, the grid's cell) of it (with ``nearest``,
        the pose of the top nearest the wheels', which know better along a corridor): a log's
        odometry can be 20-40° off a 45° turn (CSAIL), beyond what ICP from it recovers."""
        reach_m, reach_deg, resolution = reach
        if len(self.near) < self.cfg.icp.min_inliers:
            return self.delta
        if resolution not in self.built:
            self.built[resolution] = likelihood_grid.of_points(self.near, resolution, resolution, 5)
        found = correlative2d.match(
            self.built[resolution],
            voxel_downsample(scan, resolution),
            self.delta,
            reach_m,
            math.radians(reach_deg),
            self.cfg.submaps.min_score,
            keep=0.95,
            nearest=nearest,
        )
        return self.delta if found is None else found.T


@dataclass
class ScanLog:
    """A single robot's scans as the mapper takes them, whatever log they came from."""

    path: str
    kind: str  # "CARMEN" or "URG-04LX"
    scans: list  # (N_k, 2) points, robot frame
    odometry: list  # [x, y, theta] or None per scan
    stamps: np.ndarray  # the log's, in nanoseconds (stamps.py)
    reference: Optional[np.ndarray] = None  # (N, 3) poses the log gives (CARMEN's corrected logs)
    nominal_odometry: bool = False  # odometry from encoder ticks through a spec-sheet geometry
    odometry_source: str = "wheel encoders"  # CARMEN: "ODOM lines", "laser lines" or "none"


def read_log(path, cfg: ScanMappingConfig = ScanMappingConfig()) -> Optional[ScanLog]:
    """The scans of a CARMEN or URG-04LX log, recognised by content; None if it is neither."""
    from pathlib import Path

    from ..datasets import carmen, urg04lx

    def near(points: np.ndarray) -> np.ndarray:
        return points[np.linalg.norm(points, axis=1) < cfg.max_range]

    if not Path(path).is_file():
        raise RecordingError(f"{path}: no such file")
    if carmen.is_carmen(path):
        data = carmen.read(path)
        poses = [s.pose for s in data.scans]
        return ScanLog(
            str(path),
            "CARMEN",
            [near(s.points()) for s in data.scans],
            [s.odometry for s in data.scans],
            np.array([s.stamp_ns for s in data.scans], dtype=np.int64),
            np.array(poses) if all(p is not None for p in poses) else None,
            odometry_source=data.odometry_source,
        )
    if urg04lx.is_urg04lx(path):
        urg = urg04lx.read(path)
        wheels = cfg.wheels
        scans = [
            near(
                np.column_stack([r * np.cos(urg.angles) + wheels.laser_offset_m, r * np.sin(urg.angles)])[
                    np.isfinite(r)
                ]
            )
            for r in urg.ranges
        ]
        odometry = urg04lx.wheel_odometry(
            urg.encoders, wheels.wheel_radius_m, wheels.half_axle_m, wheels.ticks_per_revolution
        )
        return ScanLog(str(path), "URG-04LX", scans, list(odometry), urg.stamps_ns, nominal_odometry=True)
    return None


def run(dataset: Dataset, cfg: MappingConfig, progress: Progress = silent) -> MapResult:
    """Map a CARMEN or URG-04LX log with ``cfg.single_robot``; tick odometry is scaled onto ICP."""
    progress("reading the log", 0, None, str(dataset.path))
    scan_log = read_log(dataset.path, cfg.single_robot)
    if scan_log is None:
        raise RecordingError(f"{dataset.path}: neither a CARMEN nor a URG-04LX log")
    progress("reading the log", 1, 1)
    calibrate = scan_log.nominal_odometry
    result = map_scans(scan_log.scans, scan_log.odometry, scan_log.stamps, cfg.single_robot, progress, calibrate)
    return MapResult(dataset, SINGLE_ROBOT, result, scan_log)
