"""Loops closed in the plane on 3D scans: the single-robot mode's back end (graph/scan_slam.py)
run on each scan's vertical structure.

Each scan's vertical structure (walls, trunks, posts: the cells where its points rise over a
height band, seen level) is a 2D scan in its heading frame; the chain's poses in the plane and
their steps, with the covariance the 3D factors give plus a floor, its chain. Submaps,
branch-and-bound search over the estimate's uncertainty, verification and closing as it goes
then find closures far beyond the reach of ICP from the estimate. A closure relates two heading
frames; ``seed`` lifts it to 3D (height and tilt from the chain) for a 3D registration to refine.
"""

from __future__ import annotations

import logging
import math
from typing import Optional

import gtsam
from gtsam.symbol_shorthand import X  # X(k): the scanner at scan k
import numpy as np

from ..config import PlaneClosureConfig, ScanMappingConfig
from ..geometry import se2, se3
from ..progress import Progress, silent
from .platoon_graph import _pose
from .scan_slam import ScanSlam, SlamResult

log = logging.getLogger(__name__)
PLANAR = [3, 4, 2]  # x, y, yaw in Pose3's [rotation, translation] tangent


def structure(points: np.ndarray, T: np.ndarray, cfg: PlaneClosureConfig) -> np.ndarray:
    """The vertical structure of a scan (``points``, scanner frame) taken at pose ``T``, as a 2D
    scan: the centres (heading frame, m) of the cells of ``structure_cell_m`` within
    ``structure_range_m`` where its points between the heights of ``structure_band_m`` (above
    the scanner, level) span ``structure_height_m`` or more. Walls and trunks stand the same
    from every side; the ground, cars' roofs and bushes' tops, which a slice cuts differently
    from each place, do not."""
    level = points @ se3.tilt(T)[:3, :3].T
    low, high = cfg.structure_band_m
    keep = (level[:, 2] > low) & (level[:, 2] < high)
    keep &= np.linalg.norm(level[:, :2], axis=1) < cfg.structure_range_m
    level = level[keep]
    cells = np.floor(level[:, :2] / cfg.structure_cell_m).astype(np.int64)
    found, which = np.unique(cells, axis=0, return_inverse=True)
    which = which.ravel()
    bottom, top = np.full(len(found), np.inf), np.full(len(found), -np.inf)
    np.minimum.at(bottom, which, level[:, 2])
    np.maximum.at(top, which, level[:, 2])
    return (found[top - bottom >= cfg.structure_height_m] + 0.5) * cfg.structure_cell_m


def plane_chain(
    poses: np.ndarray, steps: Optional[list], cfg: PlaneClosureConfig
) -> tuple[list, gtsam.NonlinearFactorGraph]:
    """The chain in the plane: each pose's x, y and heading, and its steps as Pose2 factors whose
    covariance is the 3D steps' marginal in x, y and heading (``steps``: each step's 6 x 6
    information, [rotation, translation]; the tilt of a step ignored; None: nothing but the
    floor) with ``step_floor`` added."""
    chain = [se3.planar(T) for T in poses]
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(X(0), _pose(chain[0]), gtsam.noiseModel.Constrained.All(3)))
    floor_m, floor_fraction, floor_deg = cfg.step_floor
    for k in range(1, len(chain)):
        step = se2.inverse(chain[k - 1]) @ chain[k]
        position = floor_m + floor_fraction * float(np.linalg.norm(step[:2, 2]))
        covariance = np.diag([position**2, position**2, math.radians(floor_deg) ** 2]) + 1e-12 * np.eye(3)
        if steps is not None:
            covariance += np.linalg.inv(steps[k - 1])[np.ix_(PLANAR, PLANAR)]
        noise = gtsam.noiseModel.Gaussian.Covariance(covariance)
        graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), _pose(step), noise))
    return chain, graph


def close_in_plane(
    clouds: list, poses: np.ndarray, steps: Optional[list], cfg: PlaneClosureConfig, progress: Progress = silent
) -> SlamResult:
    """The single-robot 2D back end on the vertical structure of ``clouds`` (each (N, 3), its
    scanner's frame) at ``poses`` (the chain's, 4 x 4); ``steps`` as plane_chain's."""
    flat = [structure(points, T, cfg) for points, T in zip(clouds, poses)]
    chain, factors = plane_chain(poses, steps, cfg)
    back_end = ScanMappingConfig(max_range=cfg.structure_range_m, map_voxel=cfg.structure_cell_m, submaps=cfg.submaps)
    found = ScanSlam(flat, chain, factors, back_end).run(progress)
    accepted = sum(c.accepted for c in found.closures)
    log.info("loops in the plane: %d of %d closures accepted", accepted, len(found.closures))
    return found


def accepted_pairs(found: SlamResult) -> list:
    """The accepted closures, one per (earlier, later) pair (two submaps may hold the same scan)."""
    return list({(c.earlier, c.later): c for c in found.closures if c.accepted}.values())


def seed(closure, earlier: np.ndarray, later: np.ndarray) -> np.ndarray:
    """``closure`` (between two heading frames) as the 3D pose of its later scan in its earlier
    scan's frame, the height and tilt from their poses ``earlier`` and ``later``."""
    level = se3.from_planar(closure.T, later[2, 3] - earlier[2, 3])
    return se3.inverse(se3.tilt(earlier)) @ level @ se3.tilt(later)


def planar_move(seed_T: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """How far ``T`` moves from ``seed_T`` in the plane (m) and heading (degrees): what the
    plane's closure said. Height and tilt are the 3D registration's to set (a chain's tilt is
    only level within a few degrees)."""
    D = se3.inverse(seed_T) @ T
    return float(np.linalg.norm(D[:2, 3])), abs(math.degrees(math.atan2(D[1, 0], D[0, 0])))
