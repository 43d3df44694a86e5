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

import gtsam
import numpy as np

from ..config import GraphConfig
from ..geometry import se2

log = logging.getLogger(__name__)


def _pose(T: np.ndarray) -> gtsam.Pose2:
    x, y, th = se2.to_xytheta(T)
    return gtsam.Pose2(x, y, th)


def _matrix(p: gtsam.Pose2) -> np.ndarray:
    return se2.from_xytheta(p.x(), p.y(), p.theta())


def optimize_cycles(cycles: list, cfg: GraphConfig) -> None:
    """Replace each cycle's lead and follower poses by the graph's optimum (in place)."""
    L, F = (lambda t: gtsam.symbol("l", t)), (lambda t: gtsam.symbol("f", t))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    panel_noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([cfg.panel_sigma_m, cfg.panel_sigma_m, math.radians(cfg.panel_sigma_deg)]))
    for t, c in enumerate(cycles):
        values.insert(L(t), _pose(c.T_world_lead))
        values.insert(F(t), _pose(c.T_world_follower))
    graph.add(gtsam.PriorFactorPose2(L(0), _pose(cycles[0].T_world_lead), gtsam.noiseModel.Constrained.All(3)))
    used_icp = 0
    for t, c in enumerate(cycles):
        if c.T_F_L_2 is not None:  # step 2: lead(t) seen from follower(t)
            graph.add(gtsam.BetweenFactorPose2(F(t), L(t), _pose(c.T_F_L_2), panel_noise))
        if t == 0:
            continue
        if c.T_F_L_1 is not None:  # step 1: lead(t) seen from follower(t-1)
            graph.add(gtsam.BetweenFactorPose2(F(t - 1), L(t), _pose(c.T_F_L_1), panel_noise))
        if c.icp is not None and c.icp_used:
            info = cfg.icp_information_scale * c.icp.information
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.icp_cauchy),
                                                   gtsam.noiseModel.Gaussian.Information(info + 1e-9 * np.eye(3)))
            graph.add(gtsam.BetweenFactorPose2(L(t - 1), L(t), _pose(c.icp.T), noise))
            used_icp += 1
        if c.T_F_L_1 is None and c.T_F_L_2 is None and not (c.icp is not None and c.icp_used):
            # Nothing ties this cycle to the last: keep the dead-reckoned step, loosely.
            step = se2.inverse(cycles[t - 1].T_world_lead) @ c.T_world_lead
            graph.add(gtsam.BetweenFactorPose2(L(t - 1), L(t), _pose(step), gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
    for t, c in enumerate(cycles):  # a follower seen in neither step keeps its estimate, loosely
        if c.T_F_L_2 is None and (t + 1 >= len(cycles) or cycles[t + 1].T_F_L_1 is None):
            graph.add(gtsam.BetweenFactorPose2(L(t), F(t), _pose(se2.inverse(c.T_world_lead) @ c.T_world_follower),
                                               gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    log.info("platoon graph: %d cycles, %d factors (%d ICP)", len(cycles), graph.size(), used_icp)
    for t, c in enumerate(cycles):
        c.T_world_lead = _matrix(result.atPose2(L(t)))
        c.T_world_follower = _matrix(result.atPose2(F(t)))
