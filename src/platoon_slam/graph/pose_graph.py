"""Pose-graph optimisation of g2o files with GTSAM (Levenberg-Marquardt, 2D and 3D), and the
two objectives by which the benchmarks' optima are published: SE-Sync's (Rosen et al., IJRR
2019) and g2o's chi-squared.

The edges can be weighted as the file says (g2o's error: translation, then the vector part of
the rotation's quaternion, i.e. half the rotation angle) or as SE-Sync's objective weighs them
(isotropic: tau on the translation, kappa on the rotation), so that the optimum found is the
one a published figure refers to. The start can be the file's vertices, the odometry edges
chained, or GTSAM's chordal relaxation (LAGO in 2D, InitializePose3 in 3D), which is what
reaches the global optimum on graphs whose odometry wanders far (ais2klinik, torus3D).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any, Literal

import gtsam
import numpy as np

from ..datasets.g2o import Edge2D, Edge3D, PoseGraph, PoseGraph2D, PoseGraph3D, chain_odometry
from ..errors import PlatoonSlamError
from ..geometry import rotations, se2, se3

log = logging.getLogger(__name__)
Weights = Literal["file", "sesync"]
Start = Literal["file", "odometry", "chordal"]
HALF_ANGLE = np.diag([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])  # g2o's [t, q_vec] ~ this times [t, theta]
SWAP_HALVES = [3, 4, 5, 0, 1, 2]  # g2o's [translation, rotation] <-> GTSAM's [rotation, translation]


@dataclass
class Solution:
    poses: dict[int, np.ndarray]  # [x, y, theta] (2D) or (4,4) (3D)
    iterations: int
    seconds: float
    start: str


def sesync_weights(information: np.ndarray, dim: int) -> tuple[float, float]:
    """(kappa, tau) of SE-Sync's objective from an edge's information matrix (g2o's order):
    2D kappa = I_thth, tau = 2 / tr(I_tt^-1); 3D kappa = 3 / (2 tr(I_RR^-1)), tau = 3 / tr(I_tt^-1)."""
    t = 2 if dim == 2 else 3
    tau = t / np.trace(np.linalg.inv(information[:t, :t]))
    kappa = information[2, 2] if dim == 2 else 3.0 / (2.0 * np.trace(np.linalg.inv(information[3:, 3:])))
    return float(kappa), float(tau)


def _information(information: np.ndarray, dim: int, weights: Weights) -> np.ndarray:
    """The edge's information in GTSAM's tangent order (2D: x, y, theta; 3D: rotation, translation)."""
    if weights == "sesync":
        # |R_j - R_i R~|_F^2 = 4 (1 - cos e) ~ 2 e^2: 2 kappa on each rotation axis.
        kappa, tau = sesync_weights(information, dim)
        return np.diag([tau, tau, 2 * kappa]) if dim == 2 else np.diag([2 * kappa] * 3 + [tau] * 3)
    if dim == 2:
        return information
    info = HALF_ANGLE @ information @ HALF_ANGLE
    return info[np.ix_(SWAP_HALVES, SWAP_HALVES)]


def _g2o_information_3d(information: np.ndarray) -> np.ndarray:
    """The inverse of ``_information`` for a 3D edge: GTSAM's tangent order back to g2o's."""
    inverse_half = np.linalg.inv(HALF_ANGLE)
    return inverse_half @ information[np.ix_(SWAP_HALVES, SWAP_HALVES)] @ inverse_half


def _value(pose: np.ndarray, dim: int):
    return gtsam.Pose2(*pose) if dim == 2 else gtsam.Pose3(pose)


def _pose(values: gtsam.Values, k: int, dim: int) -> np.ndarray:
    if dim == 2:
        p = values.atPose2(k)
        return np.array([p.x(), p.y(), p.theta()])
    return values.atPose3(k).matrix()


def build(graph: PoseGraph, weights: Weights = "file") -> gtsam.NonlinearFactorGraph:
    """The between factors of every edge, and the first vertex fixed."""
    dim = graph.dim
    factors = gtsam.NonlinearFactorGraph()
    first = min(graph.poses)
    if dim == 2:
        factors.add(gtsam.PriorFactorPose2(first, _value(graph.poses[first], 2), gtsam.noiseModel.Constrained.All(3)))
    else:
        factors.add(gtsam.PriorFactorPose3(first, _value(graph.poses[first], 3), gtsam.noiseModel.Constrained.All(6)))
    for e in graph.edges:
        noise = gtsam.noiseModel.Gaussian.Information(_information(e.information, dim, weights))
        if dim == 2:
            factors.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.measurement), noise))
        else:
            factors.add(gtsam.BetweenFactorPose3(e.i, e.j, gtsam.Pose3(e.measurement), noise))
    return factors


def _is_diagonal(matrix: np.ndarray) -> bool:
    return not np.any(matrix - np.diag(np.diag(matrix)))


def _diagonal_copy(graph: PoseGraph, weights: Weights) -> gtsam.NonlinearFactorGraph:
    """The graph with each edge's noise reduced to its marginal sigmas, for the chordal
    relaxations: GTSAM's LAGO assumes diagonal noise and refuses full information matrices (the
    Intel Research Lab graph as commonly distributed has them). Only the starting point is
    approximate; the optimisation from it weighs each edge by its full information."""
    factors = gtsam.NonlinearFactorGraph()
    first = min(graph.poses)
    dim = graph.dim
    prior = gtsam.PriorFactorPose2 if dim == 2 else gtsam.PriorFactorPose3
    factors.add(prior(first, _value(graph.poses[first], dim), gtsam.noiseModel.Constrained.All(3 if dim == 2 else 6)))
    for e in graph.edges:
        info = _information(e.information, dim, weights)
        sigmas = np.sqrt(np.clip(np.diag(np.linalg.pinv(info)), 1e-12, None))
        noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        if dim == 2:
            factors.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.measurement), noise))
        else:
            factors.add(gtsam.BetweenFactorPose3(e.i, e.j, gtsam.Pose3(e.measurement), noise))
    return factors


def to_pose_graph(factors: gtsam.NonlinearFactorGraph, values: gtsam.Values, ids: dict[int, int]) -> PoseGraph:
    """The between factors of a GTSAM graph as a g2o pose graph with ``values`` as its
    vertices (``ids``: GTSAM key -> vertex id), the inverse of ``build``. A robust kernel is
    dropped (g2o keeps it outside the file); other factors (priors, IMU, custom) are counted in
    ``skipped`` by type."""
    edges: list = []
    skipped: dict[str, int] = {}
    dim = None
    for i in range(factors.size()):
        f: Any = factors.at(i)
        kind = type(f).__name__
        if kind not in ("BetweenFactorPose2", "BetweenFactorPose3"):
            skipped[kind] = skipped.get(kind, 0) + 1
            continue
        dim = 2 if kind.endswith("2") else 3
        noise: Any = f.noiseModel()
        noise = noise.noise() if isinstance(noise, gtsam.noiseModel.Robust) else noise
        info = noise.R().T @ noise.R()
        a, b = (ids[k] for k in f.keys())
        if dim == 2:
            m = f.measured()
            edges.append(Edge2D(a, b, np.array([m.x(), m.y(), m.theta()]), info))
        else:
            edges.append(Edge3D(a, b, f.measured().matrix(), _g2o_information_3d(info)))
    if dim is None:
        raise PlatoonSlamError("the graph has no pose-to-pose factors to write")
    poses = {v: _pose(values, k, dim) for k, v in ids.items()}
    return PoseGraph2D(poses, edges, skipped) if dim == 2 else PoseGraph3D(poses, edges, skipped)


def initial_values(
    graph: PoseGraph, factors: gtsam.NonlinearFactorGraph, start: Start, weights: Weights = "file"
) -> gtsam.Values:
    if start == "chordal":
        diagonal = factors if all(_is_diagonal(e.information) for e in graph.edges) else _diagonal_copy(graph, weights)
        if graph.dim == 2:
            # LAGO's spanning tree is the odometry chain where it reaches every pose (faster),
            # else a minimum spanning tree (ais2klinik's chain has a gap).
            chain = {e.i for e in graph.edges if e.j == e.i + 1}
            complete = all(k in chain for k in sorted(graph.poses)[:-1])
            return gtsam.lago.initialize(diagonal, useOdometricPath=complete)
        return gtsam.InitializePose3.initialize(diagonal)
    poses = graph.poses if start == "file" else chain_odometry(graph)
    missing = set(k for e in graph.edges for k in (e.i, e.j)) - set(poses)
    if missing:
        raise PlatoonSlamError(
            f"the odometry edges (i -> i+1) do not reach vertex {min(missing)}: "
            "start from the file's vertices or the chordal relaxation"
        )
    values = gtsam.Values()
    for k, pose in poses.items():
        values.insert(k, _value(pose, graph.dim))
    return values


def optimize(graph: PoseGraph, weights: Weights = "file", start: Start = "file", max_iterations: int = 200) -> Solution:
    """The optimum of the graph (first vertex fixed) by Levenberg-Marquardt from ``start``."""
    started = time.perf_counter()
    factors = build(graph, weights)
    values = initial_values(graph, factors, start, weights)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    optimizer = gtsam.LevenbergMarquardtOptimizer(factors, values, params)
    result = optimizer.optimize()
    keys = sorted(set(graph.poses) | {k for e in graph.edges for k in (e.i, e.j)})
    poses = {k: _pose(result, k, graph.dim) for k in keys}
    log.info("optimised %d poses, %d edges in %d iterations", len(poses), len(graph.edges), optimizer.iterations())
    return Solution(poses, optimizer.iterations(), time.perf_counter() - started, start)


def _matrix(pose: np.ndarray, dim: int) -> np.ndarray:
    return se2.from_xytheta(*pose) if dim == 2 else pose


def sesync_objective(graph: PoseGraph, poses: dict[int, np.ndarray]) -> float:
    """sum kappa |R_j - R_i R~_ij|_F^2 + tau |t_j - t_i - R_i t~_ij|^2 over the edges."""
    d = graph.dim
    total = 0.0
    for e in graph.edges:
        Ti, Tj, Tij = _matrix(poses[e.i], d), _matrix(poses[e.j], d), _matrix(e.measurement, d)
        kappa, tau = sesync_weights(e.information, d)
        Ri, Rj = Ti[:d, :d], Tj[:d, :d]
        total += kappa * np.sum((Rj - Ri @ Tij[:d, :d]) ** 2)
        total += tau * np.sum((Tj[:d, d] - Ti[:d, d] - Ri @ Tij[:d, d]) ** 2)
    return float(total)


def g2o_chi2(graph: PoseGraph, poses: dict[int, np.ndarray]) -> float:
    """g2o's chi-squared: e^T Omega e with e the error of Z^-1 T_i^-1 T_j as g2o defines it
    (2D: [x, y, wrapped theta]; 3D: [translation, quaternion vector part with w >= 0])."""
    d = graph.dim
    total = 0.0
    for e in graph.edges:
        if d == 2:
            delta = (
                se2.inverse(se2.from_xytheta(*e.measurement))
                @ se2.inverse(se2.from_xytheta(*poses[e.i]))
                @ se2.from_xytheta(*poses[e.j])
            )
            err = se2.to_xytheta(delta)
            err[2] = se2.wrap_angle(err[2])
        else:
            delta = se3.inverse(e.measurement) @ se3.inverse(poses[e.i]) @ poses[e.j]
            q = rotations.to_quaternion(delta[:3, :3])
            err = np.concatenate([delta[:3, 3], q[:3] if q[3] >= 0 else -q[:3]])
        total += float(err @ e.information @ err)
    return total
