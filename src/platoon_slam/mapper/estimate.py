"""What the mapper gives: each cycle's estimate, a snapshot of the online form, a run's result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..config import MappingConfig
from ..datasets.gyro import GyroTurn
from ..geometry import se3
from ..registration.icp2d import ICPResult
from ..registration.icp3d import Registration3D


@dataclass
class CyclePoses:
    """Where the robots stood during the cycle's sweep, in the world frame."""

    T_world_lead: np.ndarray  # SE(2)
    T_world_follower: np.ndarray
    z_lead: float
    T3_world_lead: Optional[np.ndarray] = None  # 6-DoF: SE(3) poses (else lifted from SE(2))
    T3_world_follower: Optional[np.ndarray] = None
    behind: dict = field(default_factory=dict)  # a longer platoon's followers behind the first -> SE(2)
    behind3: dict = field(default_factory=dict)  # ... -> SE(3), once set3_behind has set them

    def pair3(self) -> tuple[np.ndarray, np.ndarray]:
        """The SE(3) lead and follower poses, once set3 has set them."""
        if self.T3_world_lead is None or self.T3_world_follower is None:
            raise ValueError("no SE(3) poses set yet")
        return self.T3_world_lead, self.T3_world_follower

    def set3(self, lead: np.ndarray, follower: np.ndarray) -> None:
        """Set the SE(3) poses and their planar projections (x, y, heading; z)."""
        self.T3_world_lead, self.T3_world_follower = lead, follower
        self.T_world_lead, self.T_world_follower = se3.planar(lead), se3.planar(follower)
        self.z_lead = float(lead[2, 3])

    def set3_behind(self, poses: dict) -> None:
        """Set the SE(3) poses of the followers behind the first and their planar projections."""
        self.behind3 = dict(poses)
        self.behind = {name: se3.planar(T) for name, T in poses.items()}


@dataclass
class FollowerMeasured:
    """What a follower behind the first measured in the cycle: the robot ahead of it (``ahead``)
    in its step-1 and step-2 scans, its attitude, its wheels and gyro."""

    ahead: str
    position: int = 2  # this follower's place in the platoon (0: the lead)
    ahead_position: int = 1  # the robot ahead's
    T_1: Optional[np.ndarray] = None  # T_this_ahead: the robot ahead after it moved, seen from here
    T_2: Optional[np.ndarray] = None  # ... seen after this one moved too
    roll_pitch: Optional[tuple[float, float]] = None
    imu_samples: int = 1
    dead_reckoned: Optional[np.ndarray] = None  # SE(2) step: wheels, gyro (the graph's odometry factors)
    gyro_turn: Optional[GyroTurn] = None
    refused: int = 0  # panel detections refused because the gyros contradict them


@dataclass
class CycleMeasurements:
    """What the sensors and the registrations gave in the cycle: the factors' inputs."""

    T_F_L_1: Optional[np.ndarray] = None  # step-1 panel measurement (None: not found)
    T_F_L_2: Optional[np.ndarray] = None  # step-2 panel measurement
    icp: Optional[ICPResult] = None  # the 2D slice ICP to the previous cycle's
    icp_used: bool = False  # the ICP result passed its checks
    roll_pitch: Optional[tuple[float, float]] = None  # the lead's IMU during the sweep
    follower_roll_pitch: Optional[tuple[float, float]] = None
    level_roll_pitch: Optional[tuple[float, float]] = None  # the lead's attitude its sweep was levelled with
    imu_samples: dict = field(default_factory=dict)  # "lead"/"follower" -> IMU readings behind its roll/pitch
    reg3d: Optional[Registration3D] = None  # 6-DoF graph: 3D registration to the previous sweep
    reg3d_used: bool = False
    reg3d_skip: Optional[Registration3D] = None  # dead-reckoned cycles: registered to the sweep two back too
    follower_crop: Optional[np.ndarray] = None  # the T_F_L its sweep dropped the follower's returns at
    # Where the step-2 panel was missed: the follower's step from ICP of its own step-2 scans
    follower_icp: Optional[ICPResult] = None
    dead_reckoned: dict = field(default_factory=dict)  # "lead"/"follower" -> SE(2) step: wheels, gyro
    gyro_turns: dict = field(default_factory=dict)  # "lead"/"follower" -> GyroTurn over its move
    odometry: dict = field(default_factory=dict)  # robot -> its odometry pose (4, 4) as the sweep starts
    behind: dict = field(default_factory=dict)  # a longer platoon's followers behind the first -> FollowerMeasured
    behind_crops: list = field(default_factory=list)  # the T_this_lead their returns were dropped at
    sweep_ties: dict = field(default_factory=dict)  # robot -> its sweep registered to the lead's (SweepTies)

    @property
    def panel_1(self) -> bool:
        return self.T_F_L_1 is not None

    @property
    def panel_2(self) -> bool:
        return self.T_F_L_2 is not None


@dataclass
class CycleFaults:
    """What the cycle's checks noticed and left out (docs/robustness.md)."""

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
    # The platoon estimate (the registration's seed) rests on dead reckoning: no step-1 panel,
    # or a follower that had no step-2 panel the cycle before.
    seed_dead_reckoned: bool = False
    robots_lost: list = field(default_factory=list)  # followers that took no part in the cycle (lost)


@dataclass
class CycleEstimate:
    """One platoon cycle: its poses, what was measured, and what its checks noticed."""

    index: int
    stamp: float
    poses: CyclePoses
    measured: CycleMeasurements = field(default_factory=CycleMeasurements)
    faults: CycleFaults = field(default_factory=CycleFaults)
    seconds: float = 0.0  # the mapper's wall time on this cycle (with background registration: its pace)
    stamp_ns: int = 0  # ``stamp`` exactly, as the recording has it (stamps.py)

    def lifted(self) -> tuple[np.ndarray, np.ndarray]:
        """SE(3) lead and follower poses from the planar ones, the height and the IMU roll/pitch."""
        # Where the IMU's attitude was left out (a spike), the reading the sweep was levelled with.
        m, p = self.measured, self.poses
        lead = m.roll_pitch if m.roll_pitch is not None else m.level_roll_pitch
        return (
            se3.lift(p.T_world_lead, p.z_lead, lead),
            se3.lift(p.T_world_follower, p.z_lead, m.follower_roll_pitch),
        )

    def lifted_behind(self) -> dict:
        """The SE(3) poses of the followers behind the first, lifted as ``lifted`` lifts the follower."""
        m, p = self.measured, self.poses
        return {name: se3.lift(T, p.z_lead, m.behind[name].roll_pitch) for name, T in p.behind.items()}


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
    behind: list = field(default_factory=list)  # a longer platoon's followers behind the first, in order

    @property
    def robots(self) -> list[str]:
        """The platoon in order, lead first."""
        return [self.config.lead, self.config.follower, *self.behind]

    def trajectory(self, robot: str) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, (N,4,4) poses) of one robot of the platoon, one per cycle it took part in (a
        lost robot's end at its loss); the stamps are the recording's, as integer nanoseconds
        (stamps.seconds gives float seconds)."""
        poses, stamps = [], []
        lead = robot == self.config.lead
        for c in self.cycles:
            if robot in c.faults.robots_lost:
                continue
            p = c.poses
            stamps.append(c.stamp_ns)
            if robot in self.behind:
                poses.append(p.behind3[robot] if robot in p.behind3 else se3.from_planar(p.behind[robot], p.z_lead))
            elif p.T3_world_lead is not None:
                poses.append(p.T3_world_lead if lead else p.T3_world_follower)
            else:
                poses.append(se3.from_planar(p.T_world_lead if lead else p.T_world_follower, p.z_lead))
        return np.array(stamps, dtype=np.int64), np.array(poses).reshape(-1, 4, 4)
