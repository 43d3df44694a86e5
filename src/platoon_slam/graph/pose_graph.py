"""2D pose-graph optimisation with GTSAM (Levenberg-Marquardt), and the SE-Sync objective
by which published optima are stated (Rosen et al., IJRR 2019)."""

from __future__ import annotations

import gtsam
import numpy as np

from ..datasets.g2o import PoseGraph2D
from ..geometry import se2


def sesync_information(information: np.ndarray) -> np.ndarray:
    """The information SE-Sync's objective implies near its optimum: isotropic translation
    tau = 2/tr(I_tt^-1), and 2 kappa on the angle (|R_j - R_i R~|_F^2 = 4(1 - cos e) ~ 2 e^2)."""
    tau = 2.0 / np.trace(np.linalg.inv(information[:2, :2]))
    return np.diag([tau, tau, 2.0 * information[2, 2]])


def optimize_2d(graph: PoseGraph2D, max_iterations: int = 100, sesync_weights: bool = False) -> dict[int, np.ndarray]:
    """Optimal poses [x, y, theta] (first pose fixed) from the graph's initial guess.

    With ``sesync_weights`` the edges are weighted as SE-Sync's objective weighs them, so that
    the optimum can be compared with the optima it publishes."""
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for k, (x, y, th) in graph.poses.items():
        values.insert(k, gtsam.Pose2(x, y, th))
    first = min(graph.poses)
    factors.add(gtsam.PriorFactorPose2(first, values.atPose2(first), gtsam.noiseModel.Constrained.All(3)))
    for e in graph.edges:
        info = sesync_information(e.information) if sesync_weights else e.information
        noise = gtsam.noiseModel.Gaussian.Information(info)
        factors.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.measurement), noise))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-10)
    result = gtsam.LevenbergMarquardtOptimizer(factors, values, params).optimize()
    return {k: np.array([result.atPose2(k).x(), result.atPose2(k).y(), result.atPose2(k).theta()]) for k in graph.poses}


def sesync_objective_2d(graph: PoseGraph2D, poses: dict[int, np.ndarray]) -> float:
    """sum kappa |R_j - R_i R~_ij|_F^2 + tau |t_j - t_i - R_i t~_ij|^2, with kappa = I_thth and
    tau = 2 / tr(I_tt^-1) from each edge's information matrix."""
    total = 0.0
    for e in graph.edges:
        Ti, Tj, Tij = (se2.from_xytheta(*poses[e.i]), se2.from_xytheta(*poses[e.j]), se2.from_xytheta(*e.measurement))
        kappa = e.information[2, 2]
        tau = 2.0 / np.trace(np.linalg.inv(e.information[:2, :2]))
        Ri, Rj = Ti[:2, :2], Tj[:2, :2]
        total += kappa * np.sum((Rj - Ri @ Tij[:2, :2]) ** 2)
        total += tau * np.sum((Tj[:2, 2] - Ti[:2, 2] - Ri @ Tij[:2, 2]) ** 2)
    return float(total)
