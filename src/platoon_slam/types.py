"""Plain records passed between layers. Poses are numpy arrays; units are SI."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class LaserScan:
    """One 2D scan (REP-117: +inf no return, -inf too close); beam k at angle_min + k*increment."""

    stamp: float
    frame_id: str
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    tilt: float = 0.0  # servo angle reported with the scan (rad, positive raises the scan plane)
    stamp_ns: Optional[int] = None  # the stamp exactly, as the message carried it (stamps.py)

    @property
    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


@dataclass(frozen=True)
class ImuSample:
    stamp: float
    orientation: np.ndarray  # quaternion [x, y, z, w] of base in the IMU's world frame
    angular_velocity: np.ndarray  # rad/s, body frame
    linear_acceleration: np.ndarray  # m/s^2, body frame, gravity included


@dataclass(frozen=True)
class EncoderReading:
    stamp: float
    left: float  # accumulated track sprocket angle (rad)
    right: float
