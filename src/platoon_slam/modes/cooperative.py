"""Cooperative localisation of robots that measure each other (the platoon idea on the five
real robots of MR.CLAM): each robot's odometry and every robot-to-robot range and bearing in
one factor graph (GTSAM), against each robot's odometry alone.

Poses are kept on a common clock, one every ``dt`` seconds for every robot: odometry (v, omega
integrated at its own 50 Hz) gives a between factor per interval, a measurement taken at t
binds the two robots' poses at the nearest tick (a robot moves under 3 cm in dt/2 at MR.CLAM's
speeds). Range and bearing only: the measured robot's heading is not observed. Measurements
of landmarks are left out unless asked for (then their surveyed positions are priors). Each
robot starts at its first ground-truth pose, as in the data set's own benchmarks.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Optional
from dataclasses import dataclass

import gtsam
from gtsam.symbol_shorthand import M
import numpy as np

from ..config import CooperativeConfig, MappingConfig
from ..datasets import Dataset, mrclam
from ..datasets.mrclam import DataSet
from ..geometry import se2
from ..graph.platoon_graph import odometry_noise
from ..progress import Progress, silent
from .result import COOPERATIVE, MapResult

log = logging.getLogger(__name__)


def P(robot: int, k: int) -> int:
    """Robot r at tick k: keys a0, a1, ... for the first robot, b0, ... for the second."""
    return gtsam.symbol(chr(ord("a") + robot), k)


LM = M  # LM(s): landmark s


@dataclass
class Localisation:
    stamps: np.ndarray  # (K,) ticks
    poses: list[np.ndarray]  # per robot (K, 3) x, y, theta
    measurements: int
    seconds: float


def dead_reckoning(odometry: np.ndarray, start: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """The unicycle integral of (t, v, omega) rows from ``start``, sampled at ``stamps``."""
    t, v, w = odometry.T
    dt = np.diff(t, append=t[-1])
    theta = start[2] + np.concatenate([[0.0], np.cumsum(w * dt)[:-1]])
    mid = theta + 0.5 * w * dt
    x = start[0] + np.concatenate([[0.0], np.cumsum(v * dt * np.cos(mid))[:-1]])
    y = start[1] + np.concatenate([[0.0], np.cumsum(v * dt * np.sin(mid))[:-1]])
    at = np.clip(np.searchsorted(t, stamps), 0, len(t) - 1)
    return np.column_stack([x[at], y[at], theta[at]])


def localise(
    data: DataSet, cfg: CooperativeConfig = CooperativeConfig(), cooperative: bool = True, progress: Progress = silent
) -> Localisation:
    """Every robot's poses on the common clock. The graph grows in time order through iSAM2,
    each new pose started from the current estimate and its odometry, so that measurements
    are linearised near the truth (a batch start from dead reckoning, wrong by tens of
    degrees after half an hour, lets the robust kernel reject the very measurements that
    would correct it)."""
    started = time.perf_counter()
    end = min(r.odometry[-1, 0] for r in data.robots)
    stamps = np.arange(0.0, end, cfg.dt)
    robots = len(data.robots)
    paths = [dead_reckoning(robot.odometry, robot.truth[0, 1:4], stamps) for robot in data.robots]
    if not cooperative:
        return Localisation(stamps, paths, 0, time.perf_counter() - started)
    noise = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.cauchy),
        gtsam.noiseModel.Diagonal.Sigmas(np.array([cfg.bearing_sigma_rad, cfg.range_sigma_m])),
    )
    by_tick: dict[int, list] = {}
    for r, robot in enumerate(data.robots):
        for t, subject, rng, bearing in robot.measurements:
            by_tick.setdefault(int(round(t / cfg.dt)), []).append((r, int(subject), rng, bearing))
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    current: Any = None  # the estimate so far (gtsam.Values)
    tight = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-3]))
    used, marks = 0, set[int]()
    for k in range(len(stamps)):
        for r in range(robots):
            values.insert(P(r, k), _add_odometry(graph, paths[r], r, k, current, tight, cfg))
        for r, s, rng, bearing in by_tick.get(k, []):
            used += _add_measurement(graph, values, data, marks, r, k, s, rng, bearing, noise, cfg)
        isam.update(graph, values)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        current = isam.calculateEstimate() if k % 25 == 0 or k == len(stamps) - 1 else _extend(current, isam, k, robots)
        if k % 100 == 0 or k == len(stamps) - 1:
            progress("localising", k + 1, len(stamps), f"{used:,} measurements")
    poses = [
        np.array(
            [
                [current.atPose2(P(r, k)).x(), current.atPose2(P(r, k)).y(), current.atPose2(P(r, k)).theta()]
                for k in range(len(stamps))
            ]
        )
        for r in range(robots)
    ]
    log.info("%d robots, %d ticks, %d measurements", robots, len(stamps), used)
    return Localisation(stamps, poses, used, time.perf_counter() - started)


def _add_odometry(graph, path: np.ndarray, r: int, k: int, current, tight, cfg: CooperativeConfig):
    """Robot r's tick-k factor (a prior at the start, else its odometry step); its start value."""
    if k == 0:
        pose = gtsam.Pose2(*path[0])
        graph.add(gtsam.PriorFactorPose2(P(r, 0), pose, tight))
        return pose
    step = gtsam.Pose2(*path[k - 1]).between(gtsam.Pose2(*path[k]))
    sigmas = odometry_noise(
        math.hypot(step.x(), step.y()),
        step.theta(),
        cfg.odometry_sigma_fraction,
        cfg.odometry_sigma_m,
        cfg.odometry_sigma_rad,
    )
    graph.add(gtsam.BetweenFactorPose2(P(r, k - 1), P(r, k), step, sigmas))
    return current.atPose2(P(r, k - 1)).compose(step)


def _add_measurement(
    graph,
    values,
    data: DataSet,
    marks: set,
    r: int,
    k: int,
    s: int,
    rng: float,
    bearing: float,
    noise,
    cfg: CooperativeConfig,
) -> int:
    """Robot r's bearing and range to subject s at tick k (another robot, or a landmark placed
    where the data set surveyed it); 1 if used."""
    robots = len(data.robots)
    if s <= robots and s - 1 != r:
        graph.add(gtsam.BearingRangeFactorPose2(P(r, k), P(s - 1, k), gtsam.Rot2(bearing), rng, noise))
        return 1
    if s > robots and cfg.landmarks and s in data.landmarks:
        mark = np.asarray(data.landmarks[s], float)
        if s not in marks:
            marks.add(s)
            values.insert(LM(s), mark)
            graph.add(gtsam.PriorFactorPoint2(LM(s), mark, gtsam.noiseModel.Isotropic.Sigma(2, 0.01)))
        graph.add(gtsam.BearingRangeFactor2D(P(r, k), LM(s), gtsam.Rot2(bearing), rng, noise))
        return 1
    return 0


def _extend(current: Optional[gtsam.Values], isam: gtsam.ISAM2, k: int, robots: int) -> gtsam.Values:
    """The estimate with tick k's poses added (the full estimate is recomputed every 25 ticks)."""
    if current is None:
        return isam.calculateEstimate()
    for r in range(robots):
        current.insert(P(r, k), isam.calculateEstimatePose2(P(r, k)))
    return current


def errors(loc: Localisation, data: DataSet) -> list[tuple[float, float]]:
    """Per robot: RMS position error (m) and RMS heading error (deg) against Vicon at the ticks."""
    out = []
    for r, robot in enumerate(data.robots):
        t = robot.truth[:, 0]
        at = np.clip(np.searchsorted(t, loc.stamps), 0, len(t) - 1)
        truth = robot.truth[at, 1:4]
        d = np.linalg.norm(loc.poses[r][:, :2] - truth[:, :2], axis=1)
        h = se2.wrap_angle(loc.poses[r][:, 2] - truth[:, 2])
        out.append((float(np.sqrt(np.mean(d**2))), float(np.degrees(np.sqrt(np.mean(h**2))))))
    return out


def run(dataset: Dataset, cfg: MappingConfig, progress: Progress = silent) -> MapResult:
    """Localise an MR.CLAM data set's robots with ``cfg.cooperative``."""
    progress("reading the data set", 0, None, str(dataset.path))
    data = mrclam.read(dataset.path)
    progress("reading the data set", 1, 1)
    return MapResult(dataset, COOPERATIVE, localise(data, cfg.cooperative, progress=progress), data)
