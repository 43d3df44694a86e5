"""The platoon as a 6-DoF factor graph (GTSAM Pose3), for tubes whose floor pitches.

Variables: the lead's and the follower's Pose3 at every cycle. Factors:
- panel measurements (Eqs. 1-4) as Pose3 between-factors: firm in the laser plane (x, y, yaw),
  loose in height and relative roll/pitch, which a planar measurement cannot see;
- point-to-plane ICP between consecutive lead sweeps with the information its point-to-plane residuals imply
  (Cauchy kernel), so a featureless stretch constrains little along its axis;
- IMU roll/pitch of each robot as attitude factors (gravity's direction in the body frame);
- loop closures verified by 3D registration, as in the 3-DoF graph.
The first lead pose is the map frame (its roll and pitch come from the IMU).
"""

from __future__ import annotations

import logging
import math

import gtsam
import numpy as np

from ..config import GraphConfig
from ..geometry import rotations, se3
from ..platoon.measurement import lift
from ..registration.icp3d import Cloud3D, register3d
from .platoon_graph import LoopClosure

log = logging.getLogger(__name__)
L, F = (lambda t: gtsam.symbol("l", t)), (lambda t: gtsam.symbol("f", t))


def _robust(cfg: GraphConfig, information: np.ndarray):
    info = cfg.registration_information_scale * information + 1e-9 * np.eye(6)
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.icp_cauchy),
                                          gtsam.noiseModel.Gaussian.Information(info))


def _attitude(key, roll_pitch, sigma: float):
    """Gravity ('up') measured in the body frame by the IMU: R_world_body @ up_body = e_z."""
    up_body = rotations.from_rpy(roll_pitch[0], roll_pitch[1], 0.0).T @ np.array([0.0, 0.0, 1.0])
    return gtsam.AttitudeFactorPose3(key, gtsam.Unit3(np.array([0.0, 0.0, 1.0])),
                                     gtsam.noiseModel.Isotropic.Sigma(2, sigma), gtsam.Unit3(up_body))


def build_graph(cycles: list, cfg: GraphConfig) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The factor graph and its initial values (the cycles' 3D estimates)."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    deg = math.radians
    panel = gtsam.noiseModel.Diagonal.Sigmas(np.array(
        [deg(cfg.panel_sigma_tilt_deg), deg(cfg.panel_sigma_tilt_deg), deg(cfg.panel_sigma_deg),
         cfg.panel_sigma_m, cfg.panel_sigma_m, cfg.panel_sigma_z]))
    loose = gtsam.noiseModel.Isotropic.Sigma(6, 0.5)
    for t, c in enumerate(cycles):
        values.insert(L(t), gtsam.Pose3(c.T3_world_lead))
        values.insert(F(t), gtsam.Pose3(c.T3_world_follower))
    first = cycles[0].T3_world_lead
    graph.add(gtsam.PriorFactorPose3(L(0), gtsam.Pose3(first), gtsam.noiseModel.Constrained.All(6)))
    for t, c in enumerate(cycles):
        if c.roll_pitch is not None and t > 0:
            graph.add(_attitude(L(t), c.roll_pitch, deg(cfg.imu_sigma_deg)))
        if c.follower_roll_pitch is not None:
            graph.add(_attitude(F(t), c.follower_roll_pitch, deg(cfg.imu_sigma_deg)))
        if c.T_F_L_2 is not None:  # step 2: lead(t) seen from follower(t)
            graph.add(gtsam.BetweenFactorPose3(F(t), L(t), gtsam.Pose3(lift(c.T_F_L_2, 0.0, None)), panel))
        if t == 0:
            continue
        if c.T_F_L_1 is not None:  # step 1: lead(t) seen from follower(t-1)
            graph.add(gtsam.BetweenFactorPose3(F(t - 1), L(t), gtsam.Pose3(lift(c.T_F_L_1, 0.0, None)), panel))
        if c.reg3d is not None and c.reg3d_used:
            graph.add(gtsam.BetweenFactorPose3(L(t - 1), L(t), gtsam.Pose3(c.reg3d.T), _robust(cfg, c.reg3d.information)))
        if c.T_F_L_1 is None and not c.reg3d_used:
            # Nothing ties this cycle to the last: keep the dead-reckoned step, loosely.
            step = se3.inverse(cycles[t - 1].T3_world_lead) @ c.T3_world_lead
            graph.add(gtsam.BetweenFactorPose3(L(t - 1), L(t), gtsam.Pose3(step), loose))
    for t, c in enumerate(cycles):  # a follower seen in neither step keeps its estimate, loosely
        if c.T_F_L_2 is None and (t + 1 >= len(cycles) or cycles[t + 1].T_F_L_1 is None):
            rel = se3.inverse(c.T3_world_lead) @ c.T3_world_follower
            graph.add(gtsam.BetweenFactorPose3(L(t), F(t), gtsam.Pose3(rel), loose))
    return graph, values


def optimize_cycles_3d(cycles: list, cfg: GraphConfig) -> list[LoopClosure]:
    """Replace each cycle's 3D lead and follower poses by the graph's optimum (in place)."""
    graph, values = build_graph(cycles, cfg)
    result = _optimize(graph, values)
    closures: list[LoopClosure] = []
    if cfg.loop_closure:
        closures = _loop_closures(cycles, result, cfg)
        for lc in closures:
            if lc.accepted:
                graph.add(gtsam.BetweenFactorPose3(L(lc.earlier), L(lc.later), gtsam.Pose3(lc.T),
                                                   _robust(cfg, lc.information)))
        if any(lc.accepted for lc in closures):
            result = _optimize(graph, result)
    log.info("6-DoF platoon graph: %d cycles, %d factors, loop closures %d accepted of %d candidates",
             len(cycles), graph.size(), sum(lc.accepted for lc in closures), len(closures))
    for t, c in enumerate(cycles):
        c.set_pose3(result.atPose3(L(t)).matrix(), result.atPose3(F(t)).matrix())
    return closures


def _optimize(graph, values):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


def _loop_closures(cycles, result, cfg: GraphConfig) -> list[LoopClosure]:
    """Each later sweep against the nearest earlier one far enough back, verified by 3D registration."""
    reg = cfg.registration
    poses = [result.atPose3(L(t)).matrix() for t in range(len(cycles))]
    xyz = np.array([p[:3, 3] for p in poses])
    out = []
    last_closed = -np.inf
    for t in range(len(cycles)):
        if cycles[t].local_cloud is None or t - last_closed < 3:
            continue
        earlier = np.arange(0, t - cfg.loop_min_separation + 1)
        if not len(earlier):
            continue
        d = np.linalg.norm(xyz[earlier] - xyz[t], axis=1)
        s = int(earlier[np.argmin(d)])
        if d.min() > cfg.loop_radius or cycles[s].local_cloud is None:
            continue
        seed = se3.inverse(poses[s]) @ poses[t]
        res = register3d(Cloud3D.prepare(cycles[t].local_cloud, reg), Cloud3D.prepare(cycles[s].local_cloud, reg),
                         seed, reg)
        moved_m, moved_deg = res.correction(seed)
        if not res.settled(reg):
            reason, ok = "did not converge", False
        elif res.fitness < cfg.loop_min_fitness:
            reason, ok = f"fitness {res.fitness:.2f}", False
        elif res.rmse > cfg.loop_max_rmse_3d:
            reason, ok = f"rmse {res.rmse:.3f} m", False
        elif moved_m > 2 * reg.max_correction or moved_deg > reg.max_correction_deg:
            reason, ok = f"inconsistent with the estimate by {moved_m:.2f} m, {moved_deg:.1f} deg", False
        else:
            reason, ok = "registered", True
            last_closed = t
        out.append(LoopClosure(s, t, ok, reason, res.T, res.information))
        log.info("loop closure %d -> %d: %s (%s)", s, t, "accepted" if ok else "rejected", reason)
    return out
