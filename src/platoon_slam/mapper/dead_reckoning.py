"""A robot's step where no panel measured it: wheel odometry's distance, the gyro's turn."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..datasets.cycles import Cycle
from ..geometry import se2
from .state import MapperState


def wheel_step(cycle: Cycle, state: MapperState, robot: str) -> Optional[np.ndarray]:
    """The robot's SE(2) step since the last cycle by its wheel odometry (None without)."""
    now, before = cycle.odometry.get(robot), state.prev_odom.get(robot)
    if now is None or before is None:
        return None
    return se2.inverse(se2.from_xytheta(*before)) @ se2.from_xytheta(*now)


def dead_reckoning(cycle: Cycle, state: MapperState, robot: str) -> Optional[np.ndarray]:
    """Fallback motion when a panel is missing: wheel-odometry distance, and the heading
    change from the IMU where there is one (tracks skid on sand; the gyro does not)."""
    delta = wheel_step(cycle, state, robot)
    now, before = cycle.imu_yaw.get(robot), state.prev_yaw.get(robot)
    if now is None or before is None:
        return delta
    turn = float(se2.wrap_angle(now - before)) - state.gyro.drift(robot, cycle.stamp - state.prev_stamp)
    dist = float(np.hypot(*delta[:2, 2])) if delta is not None else 0.0
    return se2.from_xytheta(dist * math.cos(turn / 2), dist * math.sin(turn / 2), turn)
