"""SE(3) on homogeneous (4,4) matrices."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from . import rotations, se2


def from_rt(rot: np.ndarray, trans) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = trans
    return out


def from_xyz_rpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    return from_rt(rotations.from_rpy(roll, pitch, yaw), [x, y, z])


def from_se2(poses: np.ndarray) -> np.ndarray:
    """(N, 3, 3) planar poses as (N, 4, 4), at z = 0."""
    out = np.tile(np.eye(4), (len(poses), 1, 1))
    out[:, :2, :2], out[:, :2, 3] = poses[:, :2, :2], poses[:, :2, 2]
    return out


def heading_frame(pose: np.ndarray) -> np.ndarray:
    """The pose's position with its heading (yaw) only: the frame its levelled scans are in."""
    return from_xyz_rpy(pose[0, 3], pose[1, 3], pose[2, 3], 0.0, 0.0, np.arctan2(pose[1, 0], pose[0, 0]))


def tilt(pose: np.ndarray) -> np.ndarray:
    """The pose's roll and pitch: the pose with its heading and position taken out
    (pose = heading_frame(pose) @ tilt(pose))."""
    return inverse(heading_frame(pose)) @ pose


def inverse(pose: np.ndarray) -> np.ndarray:
    rot_t = pose[:3, :3].T
    return from_rt(rot_t, -rot_t @ pose[:3, 3])


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply T_a_b to (N,3) points expressed in b; returns them in a."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def _left_jacobian(omega: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(omega))
    k = rotations.hat(omega)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * k + k @ k / 6.0
    return np.eye(3) + (1.0 - np.cos(theta)) / theta**2 * k + (theta - np.sin(theta)) / theta**3 * k @ k


def exp(tangent: np.ndarray) -> np.ndarray:
    """Exponential map of [v (3), omega (3)] to a pose matrix."""
    v, omega = np.asarray(tangent[:3]), np.asarray(tangent[3:])
    return from_rt(rotations.so3_exp(omega), _left_jacobian(omega) @ v)


def log(pose: np.ndarray) -> np.ndarray:
    """Logarithm of a pose matrix to [v (3), omega (3)]."""
    omega = rotations.so3_log(pose[:3, :3])
    v = np.linalg.solve(_left_jacobian(omega), pose[:3, 3])
    return np.concatenate([v, omega])


# SE(2) <-> SE(3): every conversion between planar and 3D poses is here.


def planar(T3: np.ndarray) -> np.ndarray:
    """The SE(2) part of an SE(3) pose (x, y and yaw)."""
    return se2.from_xytheta(T3[0, 3], T3[1, 3], math.atan2(T3[1, 0], T3[0, 0]))


def lift(T2: np.ndarray, z: float, roll_pitch: Optional[tuple[float, float]]) -> np.ndarray:
    """A planar pose with a height and IMU roll/pitch as SE(3): levelling, then heading."""
    x, y, th = se2.to_xytheta(T2)
    roll, pitch = roll_pitch if roll_pitch is not None else (0.0, 0.0)
    return from_xyz_rpy(x, y, z, roll, pitch, th)


def from_planar(T2: np.ndarray, z: float) -> np.ndarray:
    """A planar pose at height z, level (its heading by math.atan2, as the trajectories are written)."""
    return from_xyz_rpy(T2[0, 2], T2[1, 2], z, 0.0, 0.0, math.atan2(T2[1, 0], T2[0, 0]))
