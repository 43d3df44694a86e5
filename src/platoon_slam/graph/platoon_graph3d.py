"""The platoon as a 6-DoF factor graph (GTSAM Pose3), for tubes whose floor pitches.

Variables: the lead's and the follower's Pose3 at every cycle, and each robot's IMU bias.
Factors:
- panel measurements (Eqs. 1-4) as Pose3 between-factors, sigmas from the panel error model:
  firm in the laser plane (x, y, yaw), loose in height and relative roll/pitch, which a planar
  measurement cannot see;
- point-to-plane ICP between consecutive lead sweeps with the information its residuals imply
  (Cauchy kernel), so a featureless stretch constrains little along its axis;
- IMU roll/pitch of each robot through its constant bias (estimated);
- loop closures, the slices first and then the sweeps in 3D;
- once solved, each sweep registered to the union of its neighbours at the solved poses, in
  place of the pairwise registrations (loosened along the way the robot went across a step no
  panel measured), and solved again (batch only).
The map frame is the lead's first position and heading. Batch (Levenberg-Marquardt) or one
cycle at a time (iSAM2, OnlineGraph3D); docs/method.md explains each choice.
"""

from __future__ import annotations

import logging
import math
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Optional

import gtsam
from gtsam.symbol_shorthand import B, F, L
import numpy as np

from ..config import GraphConfig, ICPConfig, Registration3DConfig
from ..datasets.gyro import GyroTurn
from ..geometry import rotations, se2, se3
from ..platoon.error_model import panel_sigmas
from ..registration.icp3d import Cloud3D, register3d
from ..registration.neighbourhood import NeighbourFit, around, fits_among, neighbour_fits, union_normals
from ..progress import Progress, silent
from .platoon_graph import (
    CLOSURE_SPACING,
    LoopClosure,
    close_loops,
    closures_along,
    end_covariance,
    lazy_uncertainty,
    nearest_earlier,
    optimize,
    platoon_size,
    robot_key,
    robust_noise,
    sigma_floor,
    uncertainty,
    verify_slice_closure,
    vertex_ids,
)
from .pose_graph import to_pose_graph

log = logging.getLogger(__name__)
BIAS = {"lead": B(0), "follower": B(1)}  # each robot's IMU


def _robust(cfg: GraphConfig, information: np.ndarray):
    return robust_noise(information, cfg.registration_information_scale, cfg.icp_cauchy)


def attitude_sigma(cfg: GraphConfig, samples: int) -> float:
    """Roll/pitch noise (rad) of the median of ``samples`` IMU readings taken standing still:
    1.25 sigma / sqrt(n) (the median's efficiency), floored for what averaging cannot remove."""
    spread = cfg.imu.sigma_deg if samples < 3 else 1.2533 * cfg.imu.sigma_deg / math.sqrt(samples)
    return math.radians(max(spread, cfg.imu.sigma_floor_deg))


def _attitude(pose_key, bias_key, roll_pitch, sigma: float) -> gtsam.CustomFactor:
    """The IMU's roll/pitch: gravity's direction ('up') in the IMU frame, which is the body
    frame turned by the robot's constant bias rotation B: R_world_body B up_imu = e_z. The
    error is the horizontal part of R_world_body B up_imu (zero when it points up)."""
    up_imu = rotations.from_rpy(roll_pitch[0], roll_pitch[1], 0.0).T @ np.array([0.0, 0.0, 1.0])
    hat_up, no_translation = rotations.hat(up_imu), np.zeros((2, 3))  # constant: computed once

    def error(factor, values, jacobians):  # called ~10^5 times on a long run: few NumPy calls
        R = values.atPose3(pose_key).rotation().matrix()
        B = values.atRot3(bias_key).matrix()
        w = B @ up_imu
        if jacobians is not None:  # right perturbations: d(R exp(a) w)/da = -R [w]x
            jacobians[0] = np.hstack([-(R @ rotations.hat(w))[:2], no_translation])
            jacobians[1] = -(R @ B @ hat_up)[:2]
        return (R @ w)[:2]

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, sigma), [pose_key, bias_key], error)


def add_cycle(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    cycles: list,
    t: int,
    cfg: GraphConfig,
    pairwise: bool = True,
) -> None:
    """Add cycle t's variables (initial values: its 3D estimates) and factors; cycle t-1 must
    be in already. The same for the batch graph and, one cycle at a time, for iSAM2. Without
    ``pairwise``, its sweep's pairwise registrations are left out (neighbourhood factors
    replace them)."""
    c = cycles[t]
    values.insert(L(t), gtsam.Pose3(c.poses.T3_world_lead))
    values.insert(F(t), gtsam.Pose3(c.poses.T3_world_follower))
    if t == 0:
        _add_gauge(graph, values, c, cfg)
    _add_within_cycle(graph, c, t, cfg)
    if t > 0:
        _add_steps(graph, cycles, t, cfg, pairwise)
    for name in c.measured.behind:
        _add_behind(graph, values, cycles, t, name, cfg)
    for robot, ties in c.measured.sweep_ties.items() if pairwise else ():  # a follower's sweep to the lead's
        key = follower_key(c, robot, t)
        for tie in sorted(ties, key=lambda tie: tie.earlier):  # in a set order: they come from two threads
            T, noise = gtsam.Pose3(tie.registration.T), _robust(cfg, tie.registration.information)
            graph.add(gtsam.BetweenFactorPose3(L(tie.earlier), key, T, noise))


def follower_key(c, robot: str, t: int) -> int:
    """The key of follower ``robot`` at cycle t: F(t) for the first follower, robot_key for one behind it."""
    follower = c.measured.behind.get(robot)
    return F(t) if follower is None else robot_key(follower.position, t)


def _add_behind(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, cycles: list, t: int, name: str, cfg: GraphConfig
) -> None:
    """Follower ``name`` (robot k of the platoon, behind the first follower) at cycle t: its
    pose, its step-2 panel of the robot ahead (the nearest still in the platoon) and its
    attitude; from the cycle before (if it took part), its step-1 panel, its ground contact,
    gyro and wheels: the first follower's factors, one pair further down the chain."""
    c, m = cycles[t], cycles[t].measured.behind[name]
    k = m.position
    key, ahead = robot_key(k, t), robot_key(m.ahead_position, t)
    values.insert(key, gtsam.Pose3(c.poses.behind3[name]))
    if t == 0:
        _add_bias(graph, values, B(k), cfg)
    if m.roll_pitch is not None and name in cycles[0].measured.behind:  # its bias is in the graph
        graph.add(_attitude(key, B(k), m.roll_pitch, attitude_sigma(cfg, m.imu_samples)))
    if m.T_2 is not None:
        T = gtsam.Pose3(se3.lift(m.T_2, 0.0, None))
        graph.add(gtsam.BetweenFactorPose3(key, ahead, T, _panel_noise(cfg, m.T_2)))
    else:  # it keeps its estimate relative to the robot ahead, loosely
        T_ahead = {0: c.poses.T3_world_lead, 1: c.poses.T3_world_follower}.get(m.ahead_position)
        rel = se3.inverse(c.poses.behind3[m.ahead] if T_ahead is None else T_ahead) @ c.poses.behind3[name]
        graph.add(gtsam.BetweenFactorPose3(ahead, key, gtsam.Pose3(rel), _LOOSE))
    if t == 0 or name not in cycles[t - 1].measured.behind:
        return
    before = robot_key(k, t - 1)
    if m.T_1 is not None:
        T = gtsam.Pose3(se3.lift(m.T_1, 0.0, None))
        graph.add(gtsam.BetweenFactorPose3(before, ahead, T, _panel_noise(cfg, m.T_1)))
    graph.add(_ground_contact(before, key, cfg.ground_sigma_m))
    _add_gyro_and_wheels(graph, before, key, m.gyro_turn, m.dead_reckoned, cfg)


def _panel_noise(cfg: GraphConfig, T_follower_lead: np.ndarray):
    position, heading = panel_sigmas(cfg.panel, T_follower_lead)
    tilt = math.radians(cfg.panel.sigma_tilt_deg)
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([tilt, tilt, heading, position, position, cfg.panel.sigma_z_m]))


_LOOSE = gtsam.noiseModel.Isotropic.Sigma(6, 0.5)  # an estimate kept where nothing measured it


def _add_gauge(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, c, cfg: GraphConfig) -> None:
    """The map frame: the lead's first position and heading; its roll and pitch are the IMU's
    to estimate like every other pose's. And the IMUs' bias rotations."""
    gauge = gtsam.noiseModel.Diagonal.Sigmas(np.array([10.0, 10.0, 1e-6, 1e-6, 1e-6, 1e-6]))
    graph.add(gtsam.PriorFactorPose3(L(0), gtsam.Pose3(c.poses.T3_world_lead), gauge))
    for key in BIAS.values():
        _add_bias(graph, values, key, cfg)


def _add_bias(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, key, cfg: GraphConfig) -> None:
    """A robot's IMU bias rotation, with its prior: the bias about the vertical is unobservable,
    held at zero."""
    bias_prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([math.radians(cfg.imu.bias_sigma_deg)] * 2 + [1e-3]))
    values.insert(key, gtsam.Rot3())
    graph.add(gtsam.PriorFactorRot3(key, gtsam.Rot3(), bias_prior))


def _add_within_cycle(graph: gtsam.NonlinearFactorGraph, c, t: int, cfg: GraphConfig) -> None:
    """Both robots' IMU attitudes and the step-2 panel: lead(t) seen from follower(t)."""
    m = c.measured
    for robot, key, roll_pitch in (("lead", L, m.roll_pitch), ("follower", F, m.follower_roll_pitch)):
        if roll_pitch is not None:
            graph.add(_attitude(key(t), BIAS[robot], roll_pitch, attitude_sigma(cfg, m.imu_samples.get(robot, 1))))
    if m.T_F_L_2 is not None:
        graph.add(
            gtsam.BetweenFactorPose3(
                F(t), L(t), gtsam.Pose3(se3.lift(m.T_F_L_2, 0.0, None)), _panel_noise(cfg, m.T_F_L_2)
            )
        )
    else:  # the follower keeps its estimate relative to the lead, loosely
        rel = se3.inverse(c.poses.T3_world_lead) @ c.poses.T3_world_follower
        graph.add(gtsam.BetweenFactorPose3(L(t), F(t), gtsam.Pose3(rel), _LOOSE))


def _add_steps(graph: gtsam.NonlinearFactorGraph, cycles: list, t: int, cfg: GraphConfig, pairwise: bool) -> None:
    """What ties cycle t to the ones before: the step-1 panel, the registrations, the
    follower's own scans, the ground contact, the wheels and gyros."""
    c, m = cycles[t], cycles[t].measured
    if m.T_F_L_1 is not None:  # step 1: lead(t) seen from follower(t-1)
        T = gtsam.Pose3(se3.lift(m.T_F_L_1, 0.0, None))
        graph.add(gtsam.BetweenFactorPose3(F(t - 1), L(t), T, _panel_noise(cfg, m.T_F_L_1)))
    if pairwise and m.reg3d is not None and m.reg3d_used:
        graph.add(gtsam.BetweenFactorPose3(L(t - 1), L(t), gtsam.Pose3(m.reg3d.T), _robust(cfg, m.reg3d.information)))
    if m.follower_icp is not None:  # a panel missed: the follower's own scans measured its step
        T = gtsam.Pose3(se3.lift(m.follower_icp.T, 0.0, None))
        graph.add(gtsam.BetweenFactorPose3(F(t - 1), F(t), T, _planar_icp_noise(cfg, m.follower_icp.information)))
    if pairwise and m.reg3d_skip is not None and t >= 2:
        noise = _robust(cfg, m.reg3d_skip.information)
        graph.add(gtsam.BetweenFactorPose3(L(t - 2), L(t), gtsam.Pose3(m.reg3d_skip.T), noise))
    for key in (L, F):
        graph.add(_ground_contact(key(t - 1), key(t), cfg.ground_sigma_m))
    _add_motion_sensors(graph, m, t, cfg)
    if m.T_F_L_1 is None:
        # Without the step-1 panel only the registration ties this cycle to the last, and its
        # robust kernel may let go: keep the dead-reckoned step too, loosely.
        step = se3.inverse(cycles[t - 1].poses.T3_world_lead) @ c.poses.T3_world_lead
        graph.add(gtsam.BetweenFactorPose3(L(t - 1), L(t), gtsam.Pose3(step), _LOOSE))


def gyro_sigmas(cfg: GraphConfig, turn: GyroTurn) -> np.ndarray:
    """A gyro factor's rotation σ per axis (rad): the turn's own, a floor, the scale factor's
    share of the turn."""
    return np.sqrt(
        turn.sigma**2 + math.radians(cfg.gyro.sigma_floor_deg) ** 2 + (cfg.gyro.scale_sigma * turn.angle) ** 2
    )


def _add_motion_sensors(graph: gtsam.NonlinearFactorGraph, m, t: int, cfg: GraphConfig) -> None:
    """Each robot's gyro over its move; the wheels too where asked for."""
    for robot, key in (("lead", L), ("follower", F)):
        _add_gyro_and_wheels(graph, key(t - 1), key(t), m.gyro_turns.get(robot), m.dead_reckoned.get(robot), cfg)


def _add_gyro_and_wheels(
    graph: gtsam.NonlinearFactorGraph, before, key, turn: Optional[GyroTurn], step: Optional[np.ndarray], cfg
) -> None:
    """One robot's gyro turn over its move and, where enabled, its dead-reckoned step."""
    if cfg.gyro.enabled and turn is not None:
        measured = gtsam.Pose3(gtsam.Rot3(turn.rotation), np.zeros(3))
        graph.add(gtsam.BetweenFactorPose3(before, key, measured, _gyro_noise(cfg, turn)))
    if cfg.odometry.enabled and step is not None:
        T = gtsam.Pose3(se3.lift(step, 0.0, None))
        graph.add(gtsam.BetweenFactorPose3(before, key, T, _odometry_noise(cfg, step)))


def _gyro_noise(cfg: GraphConfig, turn: GyroTurn):
    """The gyro's rotation σ; the translation it does not measure: zero precision, so its
    measured zero carries no weight."""
    precisions = np.concatenate([1.0 / gyro_sigmas(cfg, turn) ** 2, np.zeros(3)])
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(cfg.gyro.huber), gtsam.noiseModel.Diagonal.Precisions(precisions)
    )


def _planar_icp_noise(cfg: GraphConfig, information: np.ndarray):
    """A planar ICP's (x, y, heading) information in a Pose3 factor, roll, pitch and height as
    loose as the panel's (the IMU and the ground contact hold those)."""
    info = np.diag(
        np.square(1.0 / np.array([math.radians(cfg.panel.sigma_tilt_deg)] * 2 + [1.0, 1.0, 1.0, cfg.panel.sigma_z_m]))
    )
    axes = [3, 4, 2]  # GTSAM's tangent: rotation (roll, pitch, yaw), translation (x, y, z)
    info[np.ix_(axes, axes)] = information
    return robust_noise(info, cfg.icp_information_scale, cfg.icp_cauchy)


def _odometry_noise(cfg: GraphConfig, step: np.ndarray):
    """Wheel distance (sigma a fraction of it), gyro turn; roll, pitch and height are the IMU's
    and the registration's to say."""
    along = cfg.odometry.sigma_fraction * float(np.hypot(*step[:2, 2])) + 0.01
    return gtsam.noiseModel.Diagonal.Sigmas(
        np.array([0.2, 0.2, math.radians(cfg.imu.gyro_sigma_deg), along, along, 0.5])
    )


def _ground_contact(key_1, key_2, sigma: float) -> gtsam.CustomFactor:
    """A tracked robot drives on the floor: the chord between two of its poses is perpendicular
    to the mean of their floor normals (their body z axes), exactly so on a circular arc.
    This keeps the height continuous where no registration ties two sweeps together."""

    def error(factor, values, jacobians):  # called ~10^5 times on a long run: few NumPy calls
        X1, X2 = values.atPose3(key_1), values.atPose3(key_2)
        R1, R2 = X1.rotation().matrix(), X2.rotation().matrix()
        chord = X2.translation() - X1.translation()
        s = R1[:, 2] + R2[:, 2]  # the body z axes R e3
        norm = math.sqrt(s @ s)
        u = s / norm
        e = u @ chord
        if jacobians is not None:  # right perturbations [w, v]: R exp(w), t + R v
            du = (chord - e * u) / norm  # d(u.chord)/ds = chord (I - u u^T) / |s|
            a, b = du @ R1, du @ R2  # -du R [e3]x = (-a_y, a_x, 0)
            jacobians[0] = np.array([[-a[1], a[0], 0.0, *(-(u @ R1))]])
            jacobians[1] = np.array([[-b[1], b[0], 0.0, *(u @ R2)]])
        return np.array([e])

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, sigma), [key_1, key_2], error)


def build_graph(
    cycles: list, cfg: GraphConfig, replaced: frozenset[int] = frozenset()
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The factor graph of all cycles and its initial values; the cycles in ``replaced``
    without their pairwise registrations."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for t in range(len(cycles)):
        add_cycle(graph, values, cycles, t, cfg, t not in replaced)
    return graph, values


def _closure_factor(lc: LoopClosure, cfg: GraphConfig):
    floor = sigma_floor([math.radians(cfg.loop.sigma_floor_deg)] * 3 + [cfg.loop.sigma_floor_m] * 3)
    noise = robust_noise(lc.information, cfg.registration_information_scale, cfg.icp_cauchy, floor)
    return gtsam.BetweenFactorPose3(L(lc.earlier), L(lc.later), gtsam.Pose3(lc.T), noise)


class OnlineGraph3D:
    """The 6-DoF graph kept up to date one cycle at a time (the online form). With
    ``online_window`` (the default) it is a fixed-lag smoother over that many cycles: each
    cycle's cost is bounded, and a pose leaving the window keeps its estimate from then on
    (the old ones are marginalised into a prior). Without it (null), iSAM2 over every pose so
    far: after each cycle all are the current optimum, at a cost growing with the run.
    Loop closures are tried as the cycles come (with a window: to sweeps still in it)."""

    def __init__(self, cfg: GraphConfig, icp_cfg: ICPConfig, reg_cfg: Registration3DConfig, blocks):
        """``blocks``: the map's blocks (mapping/blocks.py), whose sweeps and slices closures register."""
        self.cfg, self.icp_cfg, self.reg_cfg, self.blocks = cfg, icp_cfg, reg_cfg, blocks
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        # QR, not Cholesky: on the 1 km tube Cholesky met a nearly singular system at cycle 540
        # (a follower pose after missed panels) and iSAM2 threw; batch LM's damping hides that.
        params.setFactorization("QR")
        self.window = cfg.online_window
        self.smoother = None if self.window is None else gtsam.IncrementalFixedLagSmoother(float(self.window), params)
        self.isam = gtsam.ISAM2(params) if self.smoother is None else None
        self.marginals = self.smoother or self.isam  # marginalCovariance(key), either way
        self.lock = threading.Lock()  # held while the poses change: snapshots see one optimum
        self.cycles: list = []
        self.closures: list[LoopClosure] = []
        self._last_closed = -np.inf
        self.biases: list[int] = []  # every robot's IMU bias key

    def add(self, cycle) -> None:
        """Add a cycle (its 3D estimates set) and update the poses it changes in place."""
        cycles = self.cycles + [cycle]  # published under the lock, with the poses
        t = len(cycles) - 1
        if t == 0:
            self.biases = [*BIAS.values(), *(B(m.position) for m in cycle.measured.behind.values())]
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        add_cycle(graph, values, cycles, t, self.cfg)
        estimate = self._update(graph, values, t)
        first = 0 if self.window is None else max(0, t - self.window)  # the poses the update may change
        if self.cfg.loop.enabled and t - self._last_closed >= CLOSURE_SPACING:
            poses = [c.poses.T3_world_lead for c in cycles[:first]] + [
                estimate.atPose3(L(k)).matrix() for k in range(first, t + 1)
            ]
            lc = _closure_for(
                self.blocks,
                poses,
                np.array([p[:3, 3] for p in poses]),
                t,
                self.cfg,
                self.icp_cfg,
                self.reg_cfg,
                lambda key: uncertainty(self.marginals, key, slice(3, 6), 2),
            )
            if lc is not None and lc.earlier < first:
                log.debug("loop closure %d -> %d not tried online: %d is out of the window", lc.earlier, t, lc.earlier)
                lc = None
            if lc is not None:
                self.closures.append(lc)
                if lc.accepted:
                    self._last_closed = t
                    closure = gtsam.NonlinearFactorGraph()
                    closure.add(_closure_factor(lc, self.cfg))
                    estimate = self._update(closure, gtsam.Values(), t)
        with self.lock:
            for k in range(first, t + 1):
                if estimate.exists(L(k)):
                    _set_poses(cycles[k], k, estimate)
            self.cycles = cycles

    def _update(self, graph, values, t: int) -> gtsam.Values:
        if self.smoother is None:
            assert self.isam is not None  # one of the two is made
            self.isam.update(graph, values)
            return self.isam.calculateEstimate()
        stamps = {key: float(t) for key in values.keys()}
        stamps.update({key: float(t) for key in self.biases})  # the IMU biases stay in the window
        self.smoother.update(graph, values, stamps)
        return self.smoother.calculateEstimate()


def optimize_cycles_3d(
    cycles: list,
    cfg: GraphConfig,
    icp_cfg: ICPConfig,
    reg_cfg: Registration3DConfig,
    blocks,
    progress: Progress = silent,
    clouds: Optional[list[Optional[Cloud3D]]] = None,
    follower_clouds: Optional[dict] = None,
) -> tuple[list[LoopClosure], Optional[np.ndarray], object]:
    """Replace each cycle's 3D lead and follower poses by the graph's optimum (in place);
    ``blocks``: the map's blocks (mapping/blocks.py), whose sweeps and slices closures register;
    ``clouds``: each cycle's prepared sweep, for the neighbourhood registrations
    (``reg_cfg.neighbours``) that then replace the pairwise ones; ``follower_clouds``: the
    followers' sweeps, prepared ((position, robot) -> cloud), fitted to the lead's around them too.
    Returns the loop closures, the (3,3) covariance of the last lead position (world axes) and
    the solved pose-to-pose factors as a g2o pose graph (IMU and level factors left out)."""
    progress("optimising the graph", 0, None)
    graph, values = build_graph(cycles, cfg)
    result = optimize(graph, values)
    closures: list[LoopClosure] = []
    if cfg.loop.enabled:
        closures = _loop_closures(cycles, blocks, graph, result, cfg, icp_cfg, reg_cfg, progress)
        progress("optimising with the loop closures", 0, None)
        result = close_loops(graph, result, closures, lambda lc: _closure_factor(lc, cfg))
    if clouds is not None and reg_cfg.neighbours:
        for _ in range(reg_cfg.neighbour_passes):
            graph, result = _with_neighbours(cycles, clouds, result, closures, cfg, reg_cfg, progress, follower_clouds)
    log.info(
        "6-DoF platoon graph: %d cycles, %d factors, loop closures %d accepted of %d candidates",
        len(cycles),
        graph.size(),
        sum(lc.accepted for lc in closures),
        len(closures),
    )
    for t, c in enumerate(cycles):
        _set_poses(c, t, result)
    last = len(cycles) - 1
    R = result.atPose3(L(last)).rotation().matrix()
    progress("the end pose's covariance", 0, None)
    body = end_covariance(graph, result, L(last))
    ids = vertex_ids(len(cycles), platoon_size(cycles))
    solved = to_pose_graph(graph, result, {key: i for key, i in ids.items() if result.exists(key)})
    return closures, None if body is None else R @ body[3:, 3:] @ R.T, solved  # tangent: [rot, trans]


def _set_poses(c, t: int, values: gtsam.Values) -> None:
    """Cycle t's poses, every robot's, from the graph's ``values``."""
    c.poses.set3(values.atPose3(L(t)).matrix(), values.atPose3(F(t)).matrix())
    behind = {name: values.atPose3(robot_key(m.position, t)).matrix() for name, m in c.measured.behind.items()}
    if behind:
        c.poses.set3_behind(behind)


def _with_neighbours(
    cycles: list,
    clouds: list,
    result: gtsam.Values,
    closures: list[LoopClosure],
    cfg: GraphConfig,
    reg_cfg: Registration3DConfig,
    progress: Progress,
    follower_clouds: Optional[dict] = None,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The graph again, every sweep registered to the union of its neighbours at the solved
    poses (registration/neighbourhood.py) in place of its pairwise registrations (the
    followers' sweeps, where they swept, to the lead's around them in place of their ties), and
    each accepted loop closure to the union of its earlier sweep's, solved from ``result``. Only
    sweeps whose own registration was used take part: one refused (dust, a stuck servo) is not
    trusted as a target either."""
    clouds = [c if t == 0 or _registered(cycles[t].measured) else None for t, c in enumerate(clouds)]
    poses = [result.atPose3(L(t)).matrix() for t in range(len(cycles))]
    reach, count = reg_cfg.neighbours, len(cycles)
    with ThreadPoolExecutor(2, thread_name_prefix="neighbours") as pool:  # NumPy and SciPy release the GIL
        normals = pool.map(lambda t: union_normals(clouds, poses, t, reach, reg_cfg), range(count))
        clouds = [
            _reported(progress, "the sweeps' normals among their neighbours", t, count, c)
            for t, c in enumerate(normals)
        ]
        found = pool.map(lambda t: neighbour_fits(clouds, poses, t, reach, reg_cfg), range(count))
        fits = {
            t: _reported(progress, "registering each sweep to its neighbours", t, count, f) for t, f in enumerate(found)
        }
    replaced = _tied_back(fits)
    graph, _ = build_graph(cycles, cfg, replaced)
    blind = np.array([t > 0 and c.measured.T_F_L_1 is None for t, c in enumerate(cycles)])  # no step-1 panel
    for t, group in fits.items():
        for fit in group:
            graph.add(_fit_factor(cfg, fit, t, _chain_floor(cfg, fit, t, blind)))
    for (t, robot), cloud in sorted((follower_clouds or {}).items()):
        for factor in _follower_fits(cycles[t], t, robot, cloud, clouds, poses, result, cfg, reg_cfg):
            graph.add(factor)
    for lc in closures:
        if lc.accepted:
            closing = _closure_fits(clouds, poses, lc, reach, reg_cfg)
            for fit in closing:
                graph.add(_fit_factor(cfg, fit, lc.later))
            if not closing:
                graph.add(_closure_factor(lc, cfg))
    log.info(
        "neighbourhood registrations: %d, replacing %d sweeps' pairwise ones",
        sum(map(len, fits.values())),
        len(replaced),
    )
    progress("optimising with the neighbourhood registrations", 0, None)
    return graph, optimize(graph, result)


def _follower_fits(c, t: int, robot: str, cloud, clouds: list, poses: list, result, cfg: GraphConfig, reg_cfg):
    """A follower's sweep at cycle t fitted to the union of the lead's sweeps around where it
    stood (at the solved poses): factors from those sweeps' lead poses to its pose, as firm as
    the chain's own fits (and as independent of them as its laser is of the lead's)."""
    key = follower_key(c, robot, t)
    if not result.exists(key):
        return []
    pose = result.atPose3(key).matrix()
    nearest = int(np.argmin([np.linalg.norm(p[:3, 3] - pose[:3, 3]) for p in poses]))
    span = around(nearest, reg_cfg.neighbours, len(clouds))
    fits = fits_among([*clouds, cloud], [*poses, pose], len(clouds), span, reg_cfg)
    return [
        gtsam.BetweenFactorPose3(
            L(fit.other),
            key,
            gtsam.Pose3(fit.T),
            robust_noise(fit.information, cfg.neighbour_information_scale, cfg.icp_cauchy, _weak_floor(cfg, fit)),
        )
        for fit in fits
    ]


def _fit_factor(cfg: GraphConfig, fit: NeighbourFit, t: int, floor: Optional[np.ndarray] = None):
    noise = robust_noise(fit.information, cfg.neighbour_information_scale, cfg.icp_cauchy, floor)
    return gtsam.BetweenFactorPose3(L(fit.other), L(t), gtsam.Pose3(fit.T), noise)


def _chain_floor(cfg: GraphConfig, fit: NeighbourFit, t: int, blind: np.ndarray) -> Optional[np.ndarray]:
    """The covariance floor of a chain's neighbourhood registration: the gap floor and the weak
    floor (None if neither). A loop closure's fits take neither: one closure's bias along its
    weakest direction does not add up step after step as the chain's does, and there it is what
    pins the drift (a hallway seed ended 0.037 m off with the weak floor on them, 0.005 without)."""
    gap, weak = _gap_floor(cfg, fit, t, blind), _weak_floor(cfg, fit)
    if gap is None or weak is None:
        return weak if gap is None else gap
    return gap + weak


def _weak_floor(cfg: GraphConfig, fit: NeighbourFit) -> Optional[np.ndarray]:
    """``neighbour_weak_sigma_m`` along the direction in which the fit's translation is least
    certain (the largest eigenvector of its marginal covariance; tangent order); None if 0."""
    if not cfg.neighbour_weak_sigma_m:
        return None
    covariance = np.linalg.inv(fit.information + 1e-9 * np.eye(6))[3:, 3:]
    weakest = np.linalg.eigh(covariance)[1][:, -1]
    floor = np.zeros((6, 6))
    floor[3:, 3:] = cfg.neighbour_weak_sigma_m**2 * np.outer(weakest, weakest)
    return floor


def _closure_fits(clouds, poses, lc: LoopClosure, reach: int, reg_cfg: Registration3DConfig) -> list[NeighbourFit]:
    """Loop closure ``lc``'s later sweep registered to the union of the earlier one's neighbours,
    placed where the closure puts them: the closure as firm as the chain's links, with their
    consistent information, where a pairwise closure is as firm as the chain only in sum and
    gives way to it (docs/method.md). It starts from the closure, not from the solution (which
    the chain may hold centimetres off), so it takes no gap floor."""
    span = around(lc.earlier, reach, len(clouds))
    placed = list(poses)
    moved = poses[lc.later] @ se3.inverse(lc.T) @ se3.inverse(poses[lc.earlier])  # earlier: where lc puts it
    for i in span:
        placed[i] = moved @ poses[i]
    return fits_among(clouds, placed, lc.later, span, reg_cfg)


def _gap_floor(cfg: GraphConfig, fit: NeighbourFit, t: int, blind: np.ndarray) -> Optional[np.ndarray]:
    """The covariance floor of sweep t's neighbourhood registration ``fit`` (tangent order):
    ``neighbour_gap_sigma_m`` along the chord between the two sweeps where a step between them
    had no step-1 panel (``blind``, by cycle), none elsewhere. Such a fit starts from a solved
    pose that rests on registrations alone, which slide along the corridor (the way the robot
    went) further than the fit pairs points (docs/method.md): it would confirm their slide and
    hold it against a loop closure. Across the corridor, in height and in rotation it stays as
    firm."""
    lo, hi = sorted((t, fit.other))
    if not cfg.neighbour_gap_sigma_m or not blind[lo + 1 : hi + 1].any():
        return None
    chord = se3.inverse(fit.T)[:3, 3]  # from sweep t to the other, in t's frame (the factor's)
    along = chord / max(float(np.linalg.norm(chord)), 1e-9)
    floor = np.zeros((6, 6))
    floor[3:, 3:] = cfg.neighbour_gap_sigma_m**2 * np.outer(along, along)
    return floor


def _reported(progress: Progress, phase: str, done: int, total: int, value):
    progress(phase, done, total)
    return value


def _registered(m) -> bool:
    return bool(m.reg3d is not None and m.reg3d_used) or m.reg3d_skip is not None


def _tied_back(fits: dict[int, list[NeighbourFit]]) -> frozenset[int]:
    """The sweeps a neighbourhood registration ties to an earlier one: their pairwise
    registrations are left out (the others keep theirs)."""
    return frozenset(max(t, f.other) for t, group in fits.items() for f in group)


def _loop_closures(
    cycles,
    blocks,
    graph,
    result,
    cfg: GraphConfig,
    icp_cfg: ICPConfig,
    reg_cfg: Registration3DConfig,
    progress: Progress = silent,
) -> list[LoopClosure]:
    """Each later sweep against the nearest earlier one far enough back (see _closure_for)."""
    poses = [result.atPose3(L(t)).matrix() for t in range(len(cycles))]
    positions = np.array([p[:3, 3] for p in poses])
    search = lazy_uncertainty(graph, result, slice(3, 6), 2)
    return closures_along(
        len(cycles),
        lambda t, s: _closure_for(blocks, poses, positions, t, cfg, icp_cfg, reg_cfg, search, s),
        cfg.loop.candidates,
        progress,
    )


def _closure_for(
    blocks,
    poses,
    positions,
    t: int,
    cfg: GraphConfig,
    icp_cfg: ICPConfig,
    reg: Registration3DConfig,
    search,
    s: Optional[int] = None,
):
    """The loop-closure candidate of cycle t (with sweep s, else the nearest earlier one),
    judged, or None when it has none; ``blocks`` gives each cycle's block (its sweeps and
    slices) in its frames.
    The horizontal slices are registered first, as in the 3-DoF graph: drift along a corridor is larger than
    the 3D registration's reach, and the dense slice sees the door frames and pillars that fix
    it; the 3D registration, seeded with that, then adds height, roll and pitch. ``search(key)``
    gives the estimate's 3-sigma uncertainty of a pose (m, rad)."""
    s = nearest_earlier(positions, t, cfg) if s is None else s
    if s is None:
        return None
    level_s, level_t = se3.heading_frame(poses[s]), se3.heading_frame(poses[t])
    seed2 = se3.planar(se3.inverse(level_s) @ level_t)
    res2, ok, reason = verify_slice_closure(blocks.slice_in(t), blocks.slice_in(s), seed2, cfg, icp_cfg, search(L(t)))
    T, information = se3.lift(res2.T, 0.0, None), np.zeros((6, 6))
    if ok:
        corrected_t = level_s @ se3.lift(res2.T, (se3.inverse(level_s) @ level_t)[2, 3], None)
        seed3 = se3.inverse(poses[s]) @ corrected_t @ se3.inverse(level_t) @ poses[t]
        res = register3d(Cloud3D.prepare(blocks.cloud_in(t), reg), Cloud3D.prepare(blocks.cloud_in(s), reg), seed3, reg)
        T, information = res.T, res.information
        moved_m, moved_deg = res.correction(seed3)
        if not res.settled(reg):
            reason, ok = "3D registration did not converge", False
        elif res.fitness < cfg.loop.min_fitness or res.rmse > cfg.loop.max_rmse_3d_m:
            reason, ok = f"3D registration fitness {res.fitness:.2f}, rmse {res.rmse:.3f} m", False
        elif moved_m > reg.max_correction or moved_deg > reg.max_correction_deg:
            reason, ok = f"3D registration {moved_m:.2f} m, {moved_deg:.1f} deg from the slices' result", False
        if ok:
            T, information = _slices_and_sweeps(res, res2, poses[s], poses[t])
    log.info("loop closure %d -> %d: %s (%s)", s, t, "accepted" if ok else "rejected", reason)
    return LoopClosure(s, t, ok, reason, T, information)


def _slices_and_sweeps(sweeps, slices, pose_s: np.ndarray, pose_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closure as each registration measures it best: x, y and heading from the dense
    horizontal slices, height, roll and pitch from the whole sweeps. Along a corridor the
    sweeps' scan lines, 5 degrees apart, barely sample the door frames that fix the axis: on a
    simulated hallway the 3D optimum lay 7 cm along it where the slices' was within 2 mm."""
    tilt_s, tilt_t = se3.tilt(pose_s), se3.tilt(pose_t)  # each pose's roll and pitch
    between_headings = tilt_s @ sweeps.T @ se3.inverse(tilt_t)
    x, y, yaw = se2.to_xytheta(slices.T)
    roll, pitch, _ = rotations.to_rpy(between_headings[:3, :3])
    between_headings = se3.from_xyz_rpy(x, y, between_headings[2, 3], roll, pitch, yaw)
    information = np.zeros((6, 6))  # GTSAM's order: rotation (roll, pitch, yaw), translation
    sweep_axes, slice_axes = [0, 1, 5], [3, 4, 2]  # roll, pitch, z; x, y, yaw
    information[np.ix_(sweep_axes, sweep_axes)] = sweeps.information[np.ix_(sweep_axes, sweep_axes)]
    information[np.ix_(slice_axes, slice_axes)] = slices.information
    return se3.inverse(tilt_s) @ between_headings @ tilt_t, information
