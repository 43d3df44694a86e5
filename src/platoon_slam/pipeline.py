"""Mapping a recording: map_recording(path, config) -> MappingResult, and the streaming
PlatoonMapper that takes one platoon cycle at a time (what the robots will run online).

Per cycle (paper Sec. 3.2-3.4):
1. find the panel in the follower's step-1 scan -> the lead's pose (Eqs. 1-2);
2. find it in the step-2 scan -> the follower's pose (Eqs. 3-4);
3. assemble the lead's sweep, level it with the IMU, cut the horizontal slice;
4. (platoon-icp) ICP the slice to the previous one, seeded with the platoon estimate, and
   update both robots from the result;
5. place the sweep in the map.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from collections import deque
from contextlib import nullcontext
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from . import mounts
from .config import MappingConfig, Registration3DConfig
from .datasets import Recording
from .datasets.cycles import Cycle, read_ahead
from .errors import RecordingError, StartPanelMissing
from .geometry import se2, se3
from .mapping.blocks import BlockMap
from .mapping.point_map import PointMap, voxel_downsample
from .platoon import estimator, panel
from .platoon.error_model import panel_sigmas
from .platoon.measurement import lift, planar, relative_pose
from .progress import Progress, silent
from .registration.icp3d import Cloud3D, Registration3D, register3d
from .registration.icp2d import ICPResult, icp2d, usable
from .sensors import tilt_scan

log = logging.getLogger(__name__)
# Wheels saying a step was more than this many times (plus 0.1 m) what the panels measured, or
# less than a this-th, is logged as slip or a robot that did not move: on simulated sand the
# ordinary slip reaches twice the step now and then (tracks slip 25 +- 10 %, more on a turn).
SLIP_RATIO, SLIP_TOLERANCE_M = 2.5, 0.10
GYRO_SAMPLES = 100  # the gyro drift is the mean of this many panel-measured turns, at most
REPEAT_MEMORY = 20  # follower scans remembered to notice one sent again
LEAD_CLEARANCE_M = 1.0  # the follower's scan odometry leaves out this radius around the lead
# A standing follower's consecutive scans register within 5 cm and 0.2 degrees of each other
# (simulated hallway and tube); a stale scan a cycle old, 0.07-2.3 m and up to 6.5 degrees
# (0.56 m or more but for the 0.07, a repeat, after 15 iterations, as after 60: 4 x cheaper).
STILL_M, STILL_RAD, STILL_ITERATIONS = 0.15, math.radians(1.0), 15


@dataclass
class CycleEstimate:
    index: int
    stamp: float
    T_world_lead: np.ndarray  # SE(2)
    T_world_follower: np.ndarray
    z_lead: float
    T_F_L_1: Optional[np.ndarray]  # step-1 panel measurement (None: not found)
    T_F_L_2: Optional[np.ndarray]  # step-2 panel measurement
    icp: Optional[ICPResult]
    icp_used: bool  # the ICP result passed its checks
    seconds: float  # the mapper's wall time on this cycle (with background registration: its pace)
    roll_pitch: Optional[tuple[float, float]] = None  # the lead's IMU during the sweep
    follower_roll_pitch: Optional[tuple[float, float]] = None
    imu_samples: dict = field(default_factory=dict)  # "lead"/"follower" -> IMU readings behind its roll/pitch
    reg3d: Optional[Registration3D] = None  # 6-DoF graph: 3D registration to the previous sweep
    reg3d_used: bool = False
    reg3d_skip: Optional[Registration3D] = None  # dead-reckoned cycles: registered to the sweep two back too
    level_roll_pitch: Optional[tuple[float, float]] = None  # the lead's attitude its sweep was levelled with
    dead_reckoned: dict = field(default_factory=dict)  # "lead"/"follower" -> SE(2) step: wheels, gyro
    T3_world_lead: Optional[np.ndarray] = None  # 6-DoF: SE(3) poses (else lifted from SE(2))
    T3_world_follower: Optional[np.ndarray] = None
    panels_refused: int = 0  # panel detections refused because the gyro contradicts them
    # Steps whose follower scan was stale: a repeat of an earlier one, or seeing the walls from
    # elsewhere than where the follower stood (its panel left out).
    stale_scans: list = field(default_factory=list)
    skipped_scans: dict = field(default_factory=dict)  # the cycle's sweep scans left out, by reason
    garbage_returns: int = 0  # sweep returns dropped as garbage (isolated, in a sweep full of them)
    imu_stuck: list = field(default_factory=list)  # robots whose IMU was stuck (left out this cycle)
    imu_jumped: list = field(default_factory=list)  # robots whose attitude jumped in the sweep (left out)
    # "lead"/"follower" -> (wheel odometry's, panels' step in m) where the two disagree
    wheel_slip: dict = field(default_factory=dict)
    reg3d_reseeded: bool = False  # registered from the last panel-measured step (dead reckoning was off)
    # Where the step-2 panel was missed: the follower's step from ICP of its own step-2 scans
    follower_icp: Optional[ICPResult] = None
    # The platoon estimate (the registration's seed) rests on dead reckoning: no step-1 panel,
    # or a follower that had no step-2 panel the cycle before.
    seed_dead_reckoned: bool = False
    stamp_ns: int = 0  # ``stamp`` exactly, as the recording has it (stamps.py)
    odometry: dict = field(default_factory=dict)  # robot -> its odometry pose (4, 4) as the sweep starts

    def lifted(self) -> tuple[np.ndarray, np.ndarray]:
        """SE(3) lead and follower poses from the planar ones, the height and the IMU roll/pitch."""
        # Where the IMU's attitude was left out (a spike), the reading the sweep was levelled with.
        lead = self.roll_pitch if self.roll_pitch is not None else self.level_roll_pitch
        return (lift(self.T_world_lead, self.z_lead, lead),
                lift(self.T_world_follower, self.z_lead, self.follower_roll_pitch))

    def set_pose3(self, lead: np.ndarray, follower: np.ndarray) -> None:
        """Set the SE(3) poses and their planar projections (x, y, heading; z)."""
        self.T3_world_lead, self.T3_world_follower = lead, follower
        self.T_world_lead, self.T_world_follower = planar(lead), planar(follower)
        self.z_lead = float(lead[2, 3])

    @property
    def panel_1(self) -> bool:
        return self.T_F_L_1 is not None

    @property
    def panel_2(self) -> bool:
        return self.T_F_L_2 is not None


@dataclass
class _HeadingReference:
    """The last accepted panel measurement, both robots' gyro yaws when it was taken, and how
    many robot steps (each robot's move is one) were made since."""

    T_F_L: Optional[np.ndarray] = None
    yaw_lead: Optional[float] = None
    yaw_follower: Optional[float] = None
    motions: int = 0


@dataclass
class Snapshot:
    """The online mapper's state at one moment: poses (N,4,4) per cycle and the map."""

    stamps: np.ndarray
    lead: np.ndarray
    follower: np.ndarray
    cloud: np.ndarray


@dataclass
class MappingResult:
    config: MappingConfig
    cycles: list[CycleEstimate] = field(default_factory=list)
    cloud: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    seconds: float = 0.0
    stage_seconds: dict = field(default_factory=dict)  # "cycles", "graph", "map": where the time went
    stopped: Optional[str] = None  # why mapping stopped early; the cycles before are kept
    loop_closures: list = field(default_factory=list)  # graph only: every candidate, judged
    end_position_covariance: Optional[np.ndarray] = None  # graph only: of the last lead position
    pose_graph: object = None  # graph only: the solved pose-to-pose factors (datasets.g2o.PoseGraph)
    recovered: object = None  # a recording cut short: what it kept (datasets.recovery.Recovery)
    # robot -> (odometry frame, base frame) as the recording's odometry names them (for map -> odom)
    odometry_frames: dict = field(default_factory=dict)

    def trajectory(self, robot: str) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, (N,4,4) poses) of the lead or the follower, one per cycle; the stamps are the
        recording's, as integer nanoseconds (stamps.seconds gives float seconds)."""
        poses = []
        lead = robot == self.config.lead
        for c in self.cycles:
            if c.T3_world_lead is not None:
                poses.append(c.T3_world_lead if lead else c.T3_world_follower)
                continue
            T2 = c.T_world_lead if lead else c.T_world_follower
            poses.append(se3.from_xyz_rpy(T2[0, 2], T2[1, 2], c.z_lead, 0.0, 0.0, math.atan2(T2[1, 0], T2[0, 0])))
        return np.array([c.stamp_ns for c in self.cycles], dtype=np.int64), np.array(poses).reshape(-1, 4, 4)


class PlatoonMapper:
    """The estimator, one cycle at a time. The world frame is the lead's pose at cycle 0.

    With ``online`` (the 6-DoF graph only) every cycle also updates the factor graph with
    iSAM2, so after each cycle every pose so far is the current optimum (the estimates already
    returned are updated in place) and the next cycle starts from it; ``snapshot()`` gives the
    map and trajectories at any time.

    With ``background`` (the batch 6-DoF graph) the 3D registrations run on two worker
    threads while the next cycles are read and measured; they are in the estimates after
    ``finish()``."""

    def __init__(self, cfg: MappingConfig, online: bool = False, background: bool = False):
        self.cfg = cfg
        self.online = None
        # The graph's map, in blocks of sweeps (the other methods place each scan as it comes).
        self.blocks = BlockMap(cfg.voxel, cfg.block_cycles)
        self._open_estimates: list[CycleEstimate] = []  # the open block's
        self._position = 0  # the next cycle's position among the mapped ones
        if online:
            if not (cfg.method == "graph" and cfg.graph.dof == 6):
                raise ValueError("the online form is the 6-DoF graph's (method: graph, graph.dof: 6)")
            from .graph.platoon_graph3d import OnlineGraph3D

            self.online = OnlineGraph3D(cfg.graph, cfg.icp, self.blocks)
        # Snapshots read the blocks from another thread: they change under the graph's lock.
        self._blocks_lock = self.online.lock if self.online is not None else nullcontext()
        p = cfg.platform
        self.T_base_tilt = mounts.T_base_tilt(p)
        self.T_base_laser2d = planar(self.T_base_tilt)  # the panel scans are taken at tilt 0
        self.T_base_panel2d = planar(mounts.T_base_panel(cfg.panel))
        self.map = PointMap(cfg.voxel)
        self.T_world_lead = np.eye(3)
        self.T_world_follower: Optional[np.ndarray] = None
        self.z = 0.0
        self._prev_slice: Optional[np.ndarray] = None
        self._registrar = _Registrar(cfg.graph.registration, background and not online)
        self._prev_T3: Optional[np.ndarray] = None
        self._prev_pitch: Optional[float] = None
        self._prev_odom: dict[str, np.ndarray] = {}
        self._prev_yaw: dict[str, float] = {}
        self._T_F_L_prime: Optional[np.ndarray] = None  # the latest step-2 measurement
        self._last_T_F_L2: Optional[np.ndarray] = None  # the previous cycle's, None if it had none
        self._heading_ref = _HeadingReference()  # the last accepted panel measurement (gyro check)
        self._last_measured_step: Optional[np.ndarray] = None  # the lead's last step both panels measured
        self._prev2_T3: Optional[np.ndarray] = None  # the lead's pose two cycles back
        self._prev_stamp = 0.0
        self._gyro_drift: dict[str, float] = {}  # robot -> its gyro's yaw drift (rad/s), from the panels
        self._gyro_samples: dict[str, int] = {}
        self._prev_follower_scan: Optional[np.ndarray] = None  # its step-2 scan, (N,2) in its base frame
        self._recent_scans: list[str] = []  # digests of the follower's last REPEAT_MEMORY panel scans
        self._still_icp = cfg.icp.model_copy(update={"iterations": min(STILL_ITERATIONS, cfg.icp.iterations)})

    # ------------------------------------------------------------------ measurements

    def measure(self, scan, predicted_T_F_L: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """T_follower_lead from one follower scan, or None when the panel is not found."""
        if scan is None:
            return None
        predicted = None
        if predicted_T_F_L is not None:  # where the panel face should be, in the laser frame
            T = se2.inverse(self.T_base_laser2d) @ predicted_T_F_L @ self.T_base_panel2d
            predicted = T[:2, 2]
        det = self.cfg.detector
        obs = panel.detect(scan.ranges, scan.angles, self.cfg.panel.width, det, predicted)
        if obs is None and predicted is not None:
            # The prediction is a hint (wheel odometry on sand is poor): look again, wider.
            wide = det.model_copy(update={"gate": det.wide_gate})
            obs = panel.detect(scan.ranges, scan.angles, self.cfg.panel.width, wide, predicted)
            if obs is None:
                # Wheels that spun (a slip burst) can put the prediction metres off: the best
                # panel-shaped face anywhere, which the gyro check then has to agree with.
                obs = panel.detect(scan.ranges, scan.angles, self.cfg.panel.width, det, None)
            if obs is not None:
                log.info("panel found %.2f m from its predicted position", float(np.linalg.norm(obs.centre - predicted)))
        if obs is None:
            return None
        return relative_pose(obs, self.T_base_laser2d, self.T_base_panel2d)

    def _odom_delta(self, cycle: Cycle, robot: str) -> Optional[np.ndarray]:
        now, before = cycle.odometry.get(robot), self._prev_odom.get(robot)
        if now is None or before is None:
            return None
        return se2.inverse(se2.from_xytheta(*before)) @ se2.from_xytheta(*now)

    def _dead_reckoning(self, cycle: Cycle, robot: str) -> Optional[np.ndarray]:
        """Fallback motion when a panel is missing: wheel-odometry distance, and the heading
        change from the IMU where there is one (tracks skid on sand; the gyro does not)."""
        delta = self._odom_delta(cycle, robot)
        now, before = cycle.imu_yaw.get(robot), self._prev_yaw.get(robot)
        if now is None or before is None:
            return delta
        turn = float(se2.wrap_angle(now - before)) - self._gyro_drift.get(robot, 0.0) * (cycle.stamp - self._prev_stamp)
        dist = float(np.hypot(*delta[:2, 2])) if delta is not None else 0.0
        return se2.from_xytheta(dist * math.cos(turn / 2), dist * math.sin(turn / 2), turn)

    # ------------------------------------------------------------------ the cycle

    def process(self, cycle: Cycle) -> CycleEstimate:
        started = time.perf_counter()
        cfg = self.cfg
        first = self.T_world_follower is None
        follower_guessed = not first and self._last_T_F_L2 is None  # it moved by dead reckoning last cycle
        T_lead_prev, T_follower_prev = self.T_world_lead.copy(), self.T_world_follower
        m1 = m2 = None
        refused, stale, slip, follower_icp = 0, [], {}, None
        if cfg.method == "odometry":
            self._odometry_update(cycle, first)
        elif first:
            for scan in (cycle.panel_scan_1, cycle.panel_scan_2):
                self._repeated(scan)  # remembered
            T_F_L = self.measure(cycle.panel_scan_2, None)
            if T_F_L is None:
                raise StartPanelMissing(f"cycle {cycle.index}: the panel is not in the follower's first scan; "
                                        "the follower's start pose cannot be known")
            m2 = T_F_L
            self._T_F_L_prime = self._last_T_F_L2 = T_F_L
            self._heading_ref = _HeadingReference(T_F_L, *self._yaws_at(cycle, 2))
            self.T_world_follower = estimator.step2_follower(self.T_world_lead, T_F_L)
        else:
            m1, m2, refused, stale = self._platoon_update(cycle)
            measured = self._measured_steps(T_lead_prev if m1 is not None and not follower_guessed else None,
                                            T_follower_prev if m1 is not None and m2 is not None else None)
            slip = self._wheel_slip(cycle, measured)
            self._calibrate_gyros(cycle, measured)
            if (m1 is None or m2 is None) and cfg.method == "graph":
                follower_icp = self._follower_scan_odometry(cycle, T_follower_prev)
            if follower_icp is not None and m1 is None and m2 is not None:
                # No step-1 panel: the follower's own step, and the lead seen from where it ended.
                self.T_world_lead = self.T_world_follower @ m2
        points_base, garbage = self._drop_garbage(cycle)
        points_base = self._self_filter(points_base)
        # Without the sweep's attitude (a spike), the reading when it began levels it.
        roll, pitch = cycle.lead_roll_pitch or cycle.imu_roll_pitch.get(cfg.lead) or (0.0, 0.0)
        level = tilt_scan.level(points_base, roll, pitch)
        sensor_height = (tilt_scan.levelling(roll, pitch) @ self.T_base_tilt[:3, 3])[2]
        slice_ = tilt_scan.horizontal_slice(level, sensor_height, cfg.slice_band)
        icp_result, used = None, False
        six_dof = cfg.method == "graph" and cfg.graph.dof == 6
        if cfg.method in ("platoon-icp", "graph") and self._prev_slice is not None and not six_dof:
            icp_result, used = self._icp_update(slice_, T_lead_prev)
        if (cfg.vertical == "imu-pitch" or six_dof) and self._prev_pitch is not None and not first:
            step = np.linalg.norm(se2.to_xytheta(se2.inverse(T_lead_prev) @ self.T_world_lead)[:2])
            self.z -= step * math.sin(0.5 * (pitch + self._prev_pitch))  # nose-down pitch is positive
        self.T_world_lead = se2.normalize(self.T_world_lead)
        self.T_world_follower = se2.normalize(self.T_world_follower)
        self._prev_pitch = pitch
        self._prev_slice = slice_
        dead_reckoned = {}  # only the graph's optional odometry factors use it
        if six_dof and cfg.graph.odometry_factors and not first:
            dead_reckoned = {"lead": self._dead_reckoning(cycle, cfg.lead),
                             "follower": self._dead_reckoning(cycle, cfg.follower)}
        self._prev_odom = dict(cycle.odometry)
        self._prev_yaw = dict(cycle.imu_yaw)
        self._prev_stamp = cycle.stamp
        graph = cfg.method == "graph"
        if not graph:  # the graph's map is built after optimisation, from its blocks
            self.map.add(self._to_world(level))
        estimate = CycleEstimate(cycle.index, cycle.stamp, self.T_world_lead.copy(), self.T_world_follower.copy(),
                                 self.z, m1, m2, icp_result, used, 0.0,
                                 roll_pitch=cycle.lead_roll_pitch,  # None: no IMU, no factor
                                 level_roll_pitch=(roll, pitch),
                                 follower_roll_pitch=cycle.follower_roll_pitch,
                                 imu_samples={"lead": cycle.imu_samples.get(cfg.lead, 1),
                                              "follower": cycle.imu_samples.get(cfg.follower, 1)},
                                 stamp_ns=cycle.stamp_ns, odometry=dict(cycle.odometry_poses))
        estimate.dead_reckoned = {r: d for r, d in dead_reckoned.items() if d is not None}
        estimate.panels_refused = refused
        estimate.stale_scans = stale
        estimate.skipped_scans = dict(cycle.skipped_scans)
        estimate.garbage_returns = garbage
        estimate.imu_stuck = list(cycle.imu_stuck)
        estimate.imu_jumped = list(cycle.imu_jumped)
        estimate.wheel_slip = slip
        estimate.follower_icp = follower_icp
        if graph:
            self._prev_follower_scan = self._follower_scan_points(cycle.panel_scan_2, self._T_F_L_prime)
        estimate.seed_dead_reckoned = not first and (m1 is None or follower_guessed)
        if graph:
            with self._blocks_lock:
                self.blocks.add(self._position, voxel_downsample(points_base, cfg.voxel), slice_)
                self._open_estimates.append(estimate)
        if six_dof:  # in the background, this waits while the registrations are AHEAD cycles behind
            self._register3d(estimate, points_base)
        if self.online is not None:
            self._update_online(estimate)
        if self.blocks.ready():
            self._close_block()
        self._position += 1
        estimate.seconds = time.perf_counter() - started
        return estimate

    def _close_block(self) -> None:
        """The open block merged, once its registrations are done."""
        self._registrar.settle()
        with self._blocks_lock:
            self.blocks.close(self._open_estimates)
            self._open_estimates = []

    def _update_online(self, estimate: CycleEstimate) -> None:
        """iSAM2 with this cycle; the platoon chain then continues from the optimum. A
        dead-reckoned cycle starts where its registration puts it (see _follow_registrations)."""
        lead, follower = estimate.lifted()
        placed = self.online.cycles
        if estimate.seed_dead_reckoned and estimate.reg3d_used and placed:
            lead, follower = _stepped(placed[-1].T3_world_lead, estimate.reg3d.T, lead, follower)
        elif estimate.seed_dead_reckoned and estimate.reg3d_skip is not None and len(placed) >= 2:
            lead, follower = _stepped(placed[-2].T3_world_lead, estimate.reg3d_skip.T, lead, follower)
        estimate.set_pose3(lead, follower)
        self.online.add(estimate)
        self.T_world_lead, self.T_world_follower = estimate.T_world_lead.copy(), estimate.T_world_follower.copy()
        self.z = estimate.z_lead
        self._prev_T3 = estimate.T3_world_lead

    def snapshot(self) -> "Snapshot":
        """The poses so far and the map rebuilt from them (online form). It may be called from
        another thread while ``process`` runs: the poses are copied under the graph's lock, as
        one optimum, and the map is built from the copies without holding up the mapper."""
        if self.online is None:
            raise ValueError("snapshot() needs the online form (PlatoonMapper(cfg, online=True))")
        with self.online.lock:
            cycles = self.online.cycles
            lead = np.array([c.T3_world_lead for c in cycles]).reshape(-1, 4, 4)
            follower = np.array([c.T3_world_follower for c in cycles]).reshape(-1, 4, 4)
            stamps = np.array([c.stamp for c in cycles])
            blocks = replace(self.blocks, blocks=list(self.blocks.blocks), open=list(self.blocks.open))
        return Snapshot(stamps, lead, follower, blocks.map(lead))

    def _register3d(self, estimate: CycleEstimate, points_base: np.ndarray) -> None:
        """6-DoF: 3D registration of this sweep to the previous one, seeded with the platoon
        estimate. A dead-reckoned estimate (no panel) may be metres off where the tracks
        slipped, so the last step the panels measured is tried as a second seed."""
        T3 = estimate.lifted()[0]
        seeds, skip = [], None
        # The previous cycle had no sweep (its servo stuck): this one registers past it too.
        previous_missing = bool(self._registrar.last_sweeps) and not len(self._registrar.last_sweeps[-1])
        if (estimate.seed_dead_reckoned or previous_missing) and self._prev2_T3 is not None:
            skip = se3.inverse(self._prev2_T3) @ self._prev_T3
        if self._prev_T3 is not None:
            seeds.append(se3.inverse(self._prev_T3) @ T3)
            if estimate.seed_dead_reckoned and self._last_measured_step is not None:
                seeds.append(self._last_measured_step)
            elif not estimate.seed_dead_reckoned:
                self._last_measured_step = seeds[0]
        self._registrar.add(estimate, points_base, seeds, skip, alone=previous_missing)
        self._prev2_T3, self._prev_T3 = self._prev_T3, T3

    def finish(self) -> None:
        """Wait for the background registrations, end their threads and close the last
        block; cycles processed after it are registered in turn."""
        self._registrar.finish()
        self._close_block()

    # What the next cycle takes from the ones before: a checkpoint's mapper state.
    _CARRIED = ("T_world_lead", "T_world_follower", "z", "_prev_slice", "_prev_T3", "_prev_pitch", "_prev_odom",
                "_prev_yaw", "_T_F_L_prime", "_last_T_F_L2", "_heading_ref",
                "_last_measured_step", "_prev2_T3", "_prev_stamp", "_gyro_drift", "_gyro_samples",
                "_prev_follower_scan", "_recent_scans")

    def state(self) -> dict:
        """The carried state (io/checkpoint.py), once the background registrations so far are
        done (their results are in the estimates a checkpoint stores)."""
        self._registrar.settle()
        return {**{name: getattr(self, name) for name in self._CARRIED}, "last_sweeps": self._registrar.last_sweeps,
                "open_block": list(self.blocks.open)}

    @property
    def map_parts(self) -> list:
        """What the map is made of so far, in order (a checkpoint writes each once): the
        graph's closed blocks, else each placed scan."""
        return self.blocks.blocks if self.cfg.method == "graph" else self.map.parts

    def restore(self, state: dict, map_parts: list, cycles: list[CycleEstimate]) -> None:
        """Carry on from a checkpoint (``cycles``: the estimates it kept): the next cycle is
        processed as if none had stopped."""
        for name in self._CARRIED:
            setattr(self, name, state[name])
        if self.cfg.method == "graph":
            self.blocks.restore(map_parts, state["open_block"])
        else:
            self.map.restore(map_parts)
        self._registrar.restore(state["last_sweeps"])
        self._open_estimates = [cycles[position] for position, _, _ in self.blocks.open]
        self._position = len(cycles)

    def _odometry_update(self, cycle: Cycle, first: bool) -> None:
        if first:
            T_F_L = self.measure(cycle.panel_scan_2, None)
            # The follower's start relative to the lead: from the panel if seen, else unknown
            # (assumed 1 m behind, logged), since wheel odometry has no relative information.
            if T_F_L is None:
                log.warning("cycle %d: no panel at the start; follower assumed 1 m behind the lead", cycle.index)
                T_F_L = se2.from_xytheta(1.0, 0.0, 0.0)
            self.T_world_follower = estimator.step2_follower(self.T_world_lead, T_F_L)
            return
        for robot in (self.cfg.lead, self.cfg.follower):
            delta = self._odom_delta(cycle, robot)
            if delta is None:
                raise RecordingError(f"cycle {cycle.index}: no wheel odometry for {robot}; the odometry method needs /{robot}/odom")
            if robot == self.cfg.lead:
                self.T_world_lead = self.T_world_lead @ delta
            else:
                self.T_world_follower = self.T_world_follower @ delta

    def _platoon_update(self, cycle: Cycle) -> tuple[Optional[np.ndarray], Optional[np.ndarray], int, list]:
        """Eqs. (1)-(4), falling back to dead reckoning (logged) where a panel is missing or
        refused; also how many detections the gyro refused, and the steps whose scan was stale."""
        stale = [step for step, scan in ((1, cycle.panel_scan_1), (2, cycle.panel_scan_2)) if self._repeated(scan)]
        for step in stale:
            log.warning("cycle %d: the follower's step-%d scan repeats one of its last %d exactly (a stale scan sent "
                        "again: its panel is where the lead was then); left out", cycle.index, step, REPEAT_MEMORY)
        predicted_1 = None
        lead_delta = self._odom_delta(cycle, self.cfg.lead)
        if lead_delta is not None and self._T_F_L_prime is not None:
            predicted_1 = self._T_F_L_prime @ lead_delta
        refused = 0
        T_F_L = self.measure(None if 1 in stale else cycle.panel_scan_1, predicted_1)
        if T_F_L is not None and not self._follower_stood_still(cycle, T_F_L):
            T_F_L = None
            stale.append(1)
        if T_F_L is not None and not self._heading_agrees(cycle, 1, T_F_L):
            T_F_L, refused = None, refused + 1
        if T_F_L is not None:
            self.T_world_lead = estimator.step1_lead(self.T_world_follower, T_F_L)
        else:
            log.warning("cycle %d: no panel measurement in step 1; lead moved by dead reckoning", cycle.index)
            fallback = self._dead_reckoning(cycle, self.cfg.lead)
            self.T_world_lead = self.T_world_lead @ (fallback if fallback is not None else np.eye(3))
        self._heading_ref.motions += 1
        predicted_2 = self._T_F_L_prime
        T_F_L2 = self.measure(None if 2 in stale else cycle.panel_scan_2, predicted_2)
        if T_F_L2 is not None and not self._heading_agrees(cycle, 2, T_F_L2):
            T_F_L2, refused = None, refused + 1
        if T_F_L2 is not None:
            self._T_F_L_prime = T_F_L2
            self.T_world_follower = estimator.step2_follower(self.T_world_lead, T_F_L2)
        else:
            log.warning("cycle %d: no panel measurement in step 2; follower moved by dead reckoning", cycle.index)
            delta = self._dead_reckoning(cycle, self.cfg.follower)
            self.T_world_follower = self.T_world_follower @ (delta if delta is not None else np.eye(3))
        self._heading_ref.motions += 1
        self._last_T_F_L2 = T_F_L2
        return T_F_L, T_F_L2, refused, sorted(stale)

    def _repeated(self, scan) -> bool:
        """Whether a follower scan's ranges are exactly those of one of its recent scans (then
        remembered): a laser's noise never returns the same ranges twice, so it is a stale scan
        sent again (a driver's buffer, a relay), whose panel is where the lead was then. Such a
        panel passes the gyro check (the platoon's gait repeats) but is a step off: on a
        simulated hallway five of them cost the loop closure (0.79 m against 0.003 m)."""
        if scan is None:
            return False
        digest = hashlib.blake2b(np.ascontiguousarray(scan.ranges).tobytes(), digest_size=16).hexdigest()
        seen = digest in self._recent_scans
        self._recent_scans = (self._recent_scans + [digest])[-REPEAT_MEMORY:]
        return seen

    def _follower_scan_points(self, scan, *leads: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """A follower scan as (N,2) points in its base frame without the lead: a disc around
        each of ``leads`` (T_follower_lead; None ones skipped). What the follower's own scan
        odometry and the stood-still check match."""
        if scan is None:
            return None
        points = se2.transform_points(self.T_base_laser2d, tilt_scan.scan_points(scan)[:, :2])
        for where in leads:
            if where is not None:
                points = points[np.linalg.norm(points - where[:2, 2], axis=1) > LEAD_CLEARANCE_M]
        return points

    def _follower_stood_still(self, cycle: Cycle, T_F_L: np.ndarray) -> bool:
        """Whether the follower's step-1 scan sees the walls where its step-2 scan of the cycle
        before did, as it must: the follower stood still in between, only the lead moved. A
        scan from elsewhere (stale: its panel is where the lead was then) registers away from
        where it stands. Without enough wall in common (or a scan before) it cannot tell."""
        # Without the lead where it is now and where it stood in the scan before.
        points = self._follower_scan_points(cycle.panel_scan_1, T_F_L, self._T_F_L_prime)
        if points is None or self._prev_follower_scan is None:
            return True
        result = icp2d(points, self._prev_follower_scan, np.eye(3), self._still_icp)
        x, y, th = se2.to_xytheta(result.T)
        if result.fitness < self.cfg.icp.min_fitness or (math.hypot(x, y) <= STILL_M and abs(th) <= STILL_RAD):
            return True
        log.warning("cycle %d: the follower's step-1 scan sees the walls %.2f m, %.1f deg from where its scan before "
                    "did, though it stood still (a stale or misplaced scan); its panel is left out", cycle.index,
                    math.hypot(x, y), math.degrees(th))
        return False

    def _follower_scan_odometry(self, cycle: Cycle, T_follower_prev: np.ndarray) -> Optional[ICPResult]:
        """The follower's step where a panel was missed: its step-2 scan (the walls around it;
        the panel's sector may be blind) registered to the previous cycle's, seeded with dead
        reckoning. Used, and logged, where it settles with enough overlap near the seed."""
        points = self._follower_scan_points(cycle.panel_scan_2, self._T_F_L_prime)
        if points is None or self._prev_follower_scan is None:
            return None
        seed = se2.inverse(T_follower_prev) @ self.T_world_follower
        result = icp2d(points, self._prev_follower_scan, seed, self.cfg.icp)
        settled = result.converged or result.last_step < self.cfg.graph.loop_max_step  # creeping along a tube
        if not usable(result, seed, self.cfg.icp, self.cfg.graph.registration.dead_reckoning_factor, settled):
            return None
        jump = se2.to_xytheta(se2.inverse(seed) @ result.T)
        log.info("cycle %d: the follower's step from its own scans (%.2f m from dead reckoning)", cycle.index,
                 float(np.hypot(jump[0], jump[1])))
        self.T_world_follower = T_follower_prev @ result.T
        return result

    def _measured_steps(self, T_lead_prev: Optional[np.ndarray], T_follower_prev: Optional[np.ndarray]) -> list:
        """(role, robot, SE(2) step) of each robot whose step this cycle the panels pinned at
        both ends (given its pose before the cycle where they did)."""
        return [(role, name, se2.inverse(before) @ after) for role, name, before, after in
                (("lead", self.cfg.lead, T_lead_prev, self.T_world_lead),
                 ("follower", self.cfg.follower, T_follower_prev, self.T_world_follower)) if before is not None]

    def _calibrate_gyros(self, cycle: Cycle, measured: list) -> None:
        """Each gyro's yaw drift rate (rad/s), as the running mean of its turn minus the panels'
        over the steps they measured: an AHRS yaw underground drifts at a near-constant rate
        (simulated: 1 degree a minute, 1 sigma), which dead reckoning then takes out."""
        dt = cycle.stamp - self._prev_stamp
        for _, name, step in measured:
            now, before = cycle.imu_yaw.get(name), self._prev_yaw.get(name)
            if now is None or before is None or dt <= 0:
                continue
            rate = float(se2.wrap_angle(now - before - se2.to_xytheta(step)[2])) / dt
            n = min(self._gyro_samples.get(name, 0), GYRO_SAMPLES - 1)
            self._gyro_drift[name] = (n * self._gyro_drift.get(name, 0.0) + rate) / (n + 1)
            self._gyro_samples[name] = n + 1

    def _wheel_slip(self, cycle: Cycle, measured: list) -> dict:
        """Each robot whose wheel odometry disagrees with the step the panels measured: tracks
        spinning in sand, or a robot that did not move when told to. Logged; the panels' step
        is the one used."""
        slip = {}
        for robot, name, step in measured:
            odometry = self._odom_delta(cycle, name)
            if odometry is None:
                continue
            wheels = float(np.hypot(*odometry[:2, 2]))
            panels = float(np.hypot(*step[:2, 2]))
            if wheels > SLIP_RATIO * panels + SLIP_TOLERANCE_M or SLIP_RATIO * wheels + SLIP_TOLERANCE_M < panels:
                log.warning("cycle %d: the %s's wheels say it moved %.2f m, the panels %.2f m (slip, or it did not "
                            "move when told)", cycle.index, robot, wheels, panels)
                slip[robot] = (wheels, panels)
        return slip

    def _yaws_at(self, cycle: Cycle, step: int) -> tuple[Optional[float], Optional[float]]:
        """The lead's and follower's gyro yaw when the step's panel scan is taken: in step 1
        the lead has moved and the follower not yet."""
        follower = (cycle.imu_yaw if step == 2 else self._prev_yaw).get(self.cfg.follower)
        return cycle.imu_yaw.get(self.cfg.lead), follower

    def _heading_agrees(self, cycle: Cycle, step: int, T_F_L: np.ndarray) -> bool:
        """Whether a panel measurement's relative heading agrees with the last accepted one
        and the turns both robots' gyros made since, within ``detector.max_turn_sigmas`` of
        their combined sigma (panel error model; gyro per robot step). A false detection (a
        wall face taken for the panel, a line fitted across its corner) is off by tens of
        degrees. Measuring against the last *accepted* one, however many steps back, keeps a
        false detection after a missed panel from becoming the reference. Without gyro
        readings everything agrees. An accepted measurement becomes the reference."""
        ref = self._heading_ref
        yaw_lead, yaw_follower = self._yaws_at(cycle, step)
        if ref.T_F_L is None or None in (yaw_lead, yaw_follower, ref.yaw_lead, ref.yaw_follower):
            self._heading_ref = _HeadingReference(T_F_L, yaw_lead, yaw_follower)
            return True
        gyro = (yaw_lead - ref.yaw_lead) - (yaw_follower - ref.yaw_follower)
        change = se2.to_xytheta(T_F_L)[2] - se2.to_xytheta(ref.T_F_L)[2]  # of the lead seen from the follower
        off = abs(float(se2.wrap_angle(change - gyro)))
        graph = self.cfg.graph
        sigma = math.hypot(panel_sigmas(graph, T_F_L)[1], panel_sigmas(graph, ref.T_F_L)[1],
                           math.radians(graph.gyro_sigma_deg) * math.sqrt(max(ref.motions, 1)))
        if off <= self.cfg.detector.max_turn_sigmas * sigma:
            self._heading_ref = _HeadingReference(T_F_L, yaw_lead, yaw_follower)
            return True
        log.warning("cycle %d: step-%d panel measurement refused: the turn it implies is %.1f deg off the gyros' "
                    "(%.0f sigma; against the panel %d robot steps before)", cycle.index, step, math.degrees(off),
                    off / sigma, ref.motions)
        return False

    def _icp_update(self, slice_: np.ndarray, T_lead_prev: np.ndarray) -> tuple[ICPResult, bool]:
        """Sec. 3.3-3.4: ICP seeded with the platoon estimate; both robots follow its result."""
        seed = se2.inverse(T_lead_prev) @ self.T_world_lead
        result = icp2d(slice_, self._prev_slice, seed, self.cfg.icp)
        if not usable(result, seed, self.cfg.icp):
            jump = se2.to_xytheta(se2.inverse(seed) @ result.T)
            log.info("ICP not used (converged=%s, fitness=%.2f, correction %.2f m %.1f deg)",
                     result.converged, result.fitness, np.hypot(jump[0], jump[1]), math.degrees(jump[2]))
            return result, False
        correction = T_lead_prev @ result.T @ se2.inverse(self.T_world_lead)
        self.T_world_lead = T_lead_prev @ result.T
        if self._T_F_L_prime is not None:
            self.T_world_follower = estimator.step2_follower(self.T_world_lead, self._T_F_L_prime)
        else:
            self.T_world_follower = correction @ self.T_world_follower
        return result, True

    def _self_filter(self, points_base: np.ndarray) -> np.ndarray:
        """Drop returns from the lead's own body and panel and from the follower behind it."""
        m = self.cfg.self_filter_margin
        half = mounts.body_half_extents(self.cfg.platform, m)
        points_base = tilt_scan.crop_box(points_base, np.eye(4), half)
        panel_box = se3.from_rt(np.eye(3), (self.cfg.panel.offset_x, 0.0, 0.0))
        points_base = tilt_scan.crop_box(points_base, panel_box, (0.05 + m, self.cfg.panel.width / 2 + m, 1.0))
        if self._T_F_L_prime is not None:
            x, y, th = se2.to_xytheta(se2.inverse(self._T_F_L_prime))
            points_base = tilt_scan.crop_box(points_base, se3.from_xyz_rpy(x, y, 0.0, 0.0, 0.0, th), half)
        return points_base

    def _drop_garbage(self, cycle: Cycle) -> tuple[np.ndarray, int]:
        """The lead's sweep in its base frame, and how many returns were dropped as garbage
        (tilt_scan.garbage_returns; below ``garbage_fraction`` of lone returns the sweep is
        kept whole and the robust registration copes)."""
        points = tilt_scan.sweep_to_base(cycle.sweep, self.T_base_tilt)
        garbage = tilt_scan.garbage_returns(cycle.sweep, points, self.cfg.lone_tolerance, self.cfg.garbage_fraction)
        if not garbage.any():
            return points, 0
        log.warning("cycle %d: %.0f %% of the lead sweep's returns are garbage (dust, a failing laser: they agree "
                    "with neither neighbour, or with nothing else nearby); dropped", cycle.index, 100 * garbage.mean())
        return points[~garbage], int(garbage.sum())

    def _to_world(self, level: np.ndarray) -> np.ndarray:
        x, y, th = se2.to_xytheta(self.T_world_lead)
        return se3.transform_points(se3.from_xyz_rpy(x, y, self.z, 0.0, 0.0, th), level)


class _Registrar:
    """Each sweep prepared (normals, k-d tree) and registered to the previous one, in order.
    In the background two worker threads do it (NumPy and SciPy release the interpreter lock)
    while the mapper goes on, at most ``AHEAD`` cycles behind it; otherwise at once."""

    AHEAD = 4

    def __init__(self, cfg: Registration3DConfig, background: bool):
        self.cfg = cfg
        self.pool = ThreadPoolExecutor(2, thread_name_prefix="register3d") if background else None
        self._prev: Optional[Future] = None  # the previous sweep, prepared
        self._earlier: Optional[Future] = None  # the one before it
        self._pending: deque[Future] = deque()
        self.last_sweeps: list[np.ndarray] = []  # the last two sweeps' points (checkpoints)

    def add(self, estimate: CycleEstimate, points_base: np.ndarray, seeds: list[np.ndarray],
            skip: Optional[np.ndarray] = None, alone: bool = False) -> None:
        """Register the sweep to the previous one from ``seeds``; with ``skip`` (the previous
        lead pose seen from the one before it) also to the sweep before, past the previous:
        ``alone`` where the previous sweep is missing, so that is the step's only registration
        (held to ``skip_min_fitness``: two sweeps apart overlap less)."""
        self.last_sweeps = (self.last_sweeps + [points_base])[-2:]
        # One task per cycle, preparing its sweep and then registering it to the previous one,
        # which the other worker began a cycle earlier. (Preparing and registering as separate
        # tasks kept one worker waiting on the other's preparation: benchmarks/bench_speed.py.)
        # In the background the two workers are the parallelism: their k-NN is single-threaded.
        cloud: Future = Future()
        earlier = self._earlier if skip is not None else None
        self._pending.append(self._run(_prepare_and_register, estimate, points_base, cloud, self._prev, seeds,
                                       self.cfg, 1 if self.pool else -1, earlier, skip,
                                       self.cfg.skip_min_fitness if alone else self.cfg.min_fitness))
        self._earlier, self._prev = self._prev, cloud
        while len(self._pending) > (self.AHEAD if self.pool else 0):
            self._pending.popleft().result()

    def settle(self) -> None:
        while self._pending:
            self._pending.popleft().result()

    def restore(self, last_sweeps: list[np.ndarray]) -> None:
        """The last two sweeps as a checkpoint kept them, prepared again (deterministic)."""
        self.last_sweeps = list(last_sweeps)
        prepared = []
        for points in self.last_sweeps:
            prepared.append(Future())
            prepared[-1].set_result(Cloud3D.prepare(points, self.cfg, 1 if self.pool else -1))
        self._earlier, self._prev = ([None, None] + prepared)[-2:]

    def finish(self) -> None:
        self.settle()
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None

    def _run(self, fn, *args) -> Future:
        if self.pool is not None:
            return self.pool.submit(fn, *args)
        done: Future = Future()
        done.set_result(fn(*args))
        return done


def _prepare_and_register(estimate: CycleEstimate, points_base: np.ndarray, cloud: Future,
                          previous: Optional[Future], seeds: list[np.ndarray], cfg: Registration3DConfig,
                          workers: int, earlier: Optional[Future], skip: Optional[np.ndarray],
                          skip_min_fitness: float) -> None:
    try:
        cloud.set_result(Cloud3D.prepare(points_base, cfg, workers))
    except BaseException as err:  # the next cycle's task waits on this cloud: it must not wait forever
        cloud.set_exception(err)
        raise
    if previous is not None:
        _register_pair(estimate, cloud.result(), previous.result(), seeds, cfg)
    if earlier is not None:
        _register_skip(estimate, cloud.result(), earlier.result(), skip, seeds[0], cfg, skip_min_fitness)


def _register_skip(estimate: CycleEstimate, cloud: Cloud3D, earlier: Cloud3D, skip: np.ndarray,
                   seed: np.ndarray, cfg: Registration3DConfig, min_fitness: float) -> None:
    """Where the panels missed, one registration is all that ties the lead's step: a second,
    to the sweep two back, is an independent measurement of it (their errors average in the
    graph); where the previous sweep is missing (its servo stuck), it is the only one. Seeded
    through the previous pose and the first registration (or the platoon seed)."""
    step = estimate.reg3d.T if estimate.reg3d_used else seed
    start = skip @ step
    reg = register3d(cloud, earlier, start, cfg)
    # ``skip`` is the platoon's estimate, dead-reckoned itself after a missed panel.
    if reg.usable(start, cfg, cfg.dead_reckoning_factor, min_fitness):
        estimate.reg3d_skip = reg


def _register_pair(estimate: CycleEstimate, cloud: Cloud3D, previous: Cloud3D, seeds: list[np.ndarray],
                   cfg: Registration3DConfig) -> None:
    """Register from each seed; the best usable result (settled, fit, and near its own seed)
    is used, else the first seed's is kept, unused, for the record."""
    # A seed from dead reckoning (a panel missed this cycle or the last) may be far off: allow
    # a larger correction.
    allow = cfg.dead_reckoning_factor if estimate.seed_dead_reckoned else 1.0
    results = []
    for k, seed in enumerate(seeds):
        reg = register3d(cloud, previous, seed, cfg)
        moved_m, moved_deg = reg.correction(seed)
        usable = reg.usable(seed, cfg, allow)
        results.append((usable, reg.fitness, -k, reg, moved_m, moved_deg))
        if usable and k == 0:  # the platoon's seed worked: no need for another
            break
    best = max(results, key=lambda r: r[:3]) if any(r[0] for r in results) else results[0]
    usable, _, k, reg, moved_m, moved_deg = best
    estimate.reg3d, estimate.reg3d_used, estimate.reg3d_reseeded = reg, usable, usable and k != 0
    if not usable:
        log.info("cycle %d: 3D registration not used (converged=%s, fitness=%.2f, correction %.2f m %.1f deg)",
                 estimate.index, reg.converged, reg.fitness, moved_m, moved_deg)
    elif k != 0:
        log.warning("cycle %d: registered from the last step the panels measured, %.2f m from the dead-reckoned "
                    "step (wheel slip?)", estimate.index, float(np.linalg.norm((se3.inverse(seeds[0]) @ reg.T)[:3, 3])))


def map_recording(path: Path | str, cfg: MappingConfig = MappingConfig(),
                  on_cycle: Callable[[CycleEstimate], None] = lambda c: None,
                  checkpoints: Optional[Path] = None, resume: bool = False,
                  progress: Progress = silent) -> MappingResult:
    """Map a recording with the configured method (sensor topics only, never ground truth).
    With ``checkpoints`` (a folder), the run is saved there every ``cfg.checkpoint_every``
    cycles; with ``resume`` as well, it carries on from the last save (io/checkpoint.py).
    ``progress`` hears of each phase: the cycles by the recording's seconds mapped (its span is
    in its summary; counting cycles first would read it all once more), then the graph's."""
    from . import config as cfgmod
    from .io.checkpoint import Checkpointer, identity

    started = time.perf_counter()
    result = MappingResult(cfg)
    with Recording(path) as rec:
        first, span = rec.start_time, max(rec.end_time - rec.start_time, 1e-9)
        result.recovered = rec.recovered

    def mapped(estimate: CycleEstimate) -> None:
        on_cycle(estimate)
        progress("mapping (seconds of the recording)", min(estimate.stamp - first, span), span,
                 f"{len(result.cycles)} cycles")

    mapper = PlatoonMapper(cfg, background=True)
    skipped = 0  # cycles before the follower first saw the panel
    saver = None if checkpoints is None else Checkpointer(checkpoints, identity(Path(path), cfgmod.dump(cfg)))
    if saver is not None and resume:
        result.cycles, parts, state = saver.load()
        mapper.restore(state, parts, result.cycles)
        skipped = state["skipped"]
        log.info("resuming with %d cycles from %s", len(result.cycles), checkpoints)
        for estimate in result.cycles:
            mapped(estimate)
    done = result.cycles[-1].index if result.cycles else -1
    try:
        for cycle in read_ahead(path, cfg.lead, cfg.follower, topics=cfg.topics):
            result.odometry_frames.update(cycle.odometry_frames)
            if cycle.index <= done:  # mapped before the checkpoint
                continue
            if not cycle.sweep and not result.cycles:  # the map starts with a sweep
                log.warning("cycle %d has no lead sweep; skipped", cycle.index)
                continue
            try:
                estimate = mapper.process(cycle)
            except StartPanelMissing as err:
                if result.cycles:
                    raise
                # Documented fallback: the map starts at the first cycle the panel is seen.
                log.warning("%s; the map starts at a later cycle", err)
                skipped += 1
                continue
            result.cycles.append(estimate)
            mapped(estimate)
            if saver is not None and len(result.cycles) % cfg.checkpoint_every == 0:
                saver.save(result.cycles, mapper.map_parts, {**mapper.state(), "skipped": skipped})
    except RecordingError as err:
        if not result.cycles:
            raise
        # Keep what was mapped: the caller writes it and reports why the run stopped.
        result.stopped = str(err)
        log.error("mapping stopped after %d cycles: %s", len(result.cycles), err)
    mapper.finish()
    if not result.cycles and skipped:
        raise RecordingError(f"{path}: the panel is not in the follower's first scan of any of {skipped} cycles; "
                             "the follower's start pose cannot be known")
    if not result.cycles:
        raise RecordingError(f"{path}: no complete platoon cycle found")
    stage = time.perf_counter()
    result.stage_seconds["cycles"] = stage - started
    if cfg.method == "graph":
        if cfg.graph.dof == 6:
            from .graph.platoon_graph3d import optimize_cycles_3d

            for c in result.cycles:
                c.set_pose3(*c.lifted())
            _follow_registrations(result.cycles)
            solved = optimize_cycles_3d(result.cycles, cfg.graph, cfg.icp, mapper.blocks, progress)
        else:
            from .graph.platoon_graph import optimize_cycles

            solved = optimize_cycles(result.cycles, cfg.graph, cfg.icp, mapper.blocks.slice_in, progress)
        result.loop_closures, result.end_position_covariance, result.pose_graph = solved
        result.stage_seconds["graph"] = time.perf_counter() - stage
        stage = time.perf_counter()
        progress("building the map", 0, None)
        result.cloud = mapper.blocks.map([c.T3_world_lead if c.T3_world_lead is not None else c.lifted()[0]
                                          for c in result.cycles])
    else:
        result.cloud = mapper.map.points()
    result.stage_seconds["map"] = time.perf_counter() - stage
    result.seconds = time.perf_counter() - started
    log.info("mapped in %.1f s (%s)", result.seconds,
             ", ".join(f"{name} {seconds:.1f} s" for name, seconds in result.stage_seconds.items()))
    return result


def _stepped(before: np.ndarray, step: np.ndarray, lead: np.ndarray, follower: np.ndarray) -> tuple:
    """The lead placed ``step`` after the pose ``before``, and the follower moved with it
    (its pose relative to the lead kept)."""
    placed = before @ step
    return placed, placed @ se3.inverse(lead) @ follower


def _follow_registrations(cycles: list[CycleEstimate]) -> None:
    """The graph's initial values: where a cycle's platoon estimate was dead-reckoned (no
    panel), the used 3D registration places it instead (or, without one, the registration to
    the sweep two back), and every later cycle moves with it.
    From a dead-reckoned start metres off (wheels spinning in a slip burst) the graph's robust
    kernel would let the right registration go and keep the wrong step (a 200 m tube with
    faults ended 23 m off, its registrations all within 3 cm of the truth; a hallway's step
    after a left-out sweep kept 0.8 m of wheel slip, its registration past it within 1 cm)."""
    # Re-chained step by step (never a product of corrections, whose rounding compounds).
    placed, was, placed_before = cycles[0].T3_world_lead, cycles[0].T3_world_lead, None
    moved = False  # nothing to change until the first such cycle
    for c in cycles[1:]:
        old_lead = c.T3_world_lead
        if c.seed_dead_reckoned and c.reg3d_used:
            step, moved = c.reg3d.T, True
        elif c.seed_dead_reckoned and c.reg3d_skip is not None and placed_before is not None:
            step, moved = se3.inverse(placed) @ placed_before @ c.reg3d_skip.T, True
        else:
            step = se3.inverse(was) @ old_lead
        if moved:
            c.set_pose3(*_stepped(placed, step, old_lead, c.T3_world_follower))
        placed_before, placed, was = placed, c.T3_world_lead, old_lead
