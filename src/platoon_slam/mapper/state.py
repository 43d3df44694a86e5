"""What the next cycle takes from the ones before: the mapper's carried state, which a
checkpoint stores whole (formats/checkpoint.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .checks import GyroDrift, HeadingGate, RepeatedScans


@dataclass
class FollowerState:
    """A follower behind the first one (a longer platoon): where it is, and its latest step-2
    measurement of the robot ahead."""

    T_world: np.ndarray  # SE(2)
    T_prime: np.ndarray  # T_this_ahead, measured (or assumed) when it last saw the robot ahead
    heading: HeadingGate = field(default_factory=HeadingGate)  # its last accepted panel (gyro check)


@dataclass
class MapperState:
    """The world frame is the lead's pose at the first cycle."""

    T_world_lead: np.ndarray = field(default_factory=lambda: np.eye(3))  # SE(2)
    T_world_follower: Optional[np.ndarray] = None  # None before the first cycle
    z: float = 0.0  # the lead's height
    prev_slice: Optional[np.ndarray] = None  # the lead's last horizontal slice
    prev_pitch: Optional[float] = None
    prev_odom: dict = field(default_factory=dict)  # robot -> its last wheel odometry (x, y, theta)
    prev_yaw: dict = field(default_factory=dict)  # robot -> its last gyro yaw
    prev_stamp: float = 0.0
    T_F_L_prime: Optional[np.ndarray] = None  # the latest step-2 panel measurement
    last_T_F_L2: Optional[np.ndarray] = None  # the previous cycle's, None if it had none
    prev_T3: Optional[np.ndarray] = None  # the lead's last SE(3) pose (registration seeds)
    prev2_T3: Optional[np.ndarray] = None  # and the one before it
    last_measured_step: Optional[np.ndarray] = None  # the lead's last step both panels measured (SE(3))
    prev_follower_scan: Optional[np.ndarray] = None  # its step-2 scan, (N,2) in its base frame
    heading: HeadingGate = field(default_factory=HeadingGate)  # the last accepted panel (gyro check)
    gyro: GyroDrift = field(default_factory=GyroDrift)
    repeats: RepeatedScans = field(default_factory=RepeatedScans)
    behind: dict = field(default_factory=dict)  # the followers behind the first -> FollowerState
