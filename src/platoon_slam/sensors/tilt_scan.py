"""3D scan assembly from the lead's tilt sweep, levelled with the IMU (paper Sec. 3.3).

Each 2D scan of the sweep is placed by its reported servo angle: p_base = T_base_tilt @
T_tilt_laser(tilt) @ [r cos a, r sin a, 0]. Levelling rotates base-frame points by the IMU's
roll and pitch (not its drifting yaw), giving a gravity-aligned frame whose heading is the
robot's. The horizontal slice keeps the points within a band of the levelled plane through the
sensor; ICP runs on it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import rotations, se3
from ..mounts import T_tilt_laser
from ..types import LaserScan


def scan_points(scan: LaserScan) -> np.ndarray:
    """Valid returns of one scan as (N,3) points in its laser frame (z = 0)."""
    r = scan.ranges
    ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
    a = scan.angles[ok]
    return np.column_stack([r[ok] * np.cos(a), r[ok] * np.sin(a), np.zeros(ok.sum())])


def lone_returns(scan: LaserScan, tolerance_m: float, tolerance_fraction: float) -> np.ndarray:
    """Which of the scan's valid returns (in scan_points' order) agree with neither neighbour
    ray to within tolerance_m + tolerance_fraction * range. A surface is sampled by runs of
    rays with smoothly changing ranges (an edge still has one side); a garbage return (dust, a
    failing laser) is a range drawn from anywhere."""
    r = np.asarray(scan.ranges, float)
    ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
    r = np.where(ok, r, np.nan)
    tol = tolerance_m + tolerance_fraction * r
    with np.errstate(invalid="ignore"):  # NaN neighbours agree with nothing
        agrees = np.zeros(len(r), bool)
        agrees[1:] |= np.abs(r[1:] - r[:-1]) <= tol[1:]
        agrees[:-1] |= np.abs(r[:-1] - r[1:]) <= tol[:-1]
    return ~agrees[ok]


# m, returns: in a sweep with garbage, a return kept by its scan line must also have this many
# others within this radius. Two garbage returns side by side can agree with each other (about
# 3 % of a 40 % garbage sweep's garbage survives the line test alone; 0.4 % this one too), but
# not with a surface: its returns lie 2.4 cm apart along a line at the laser's 4 m.
SUPPORT_RADIUS, SUPPORT = 0.10, 2


def garbage_returns(
    scans: Sequence[LaserScan], points_base: np.ndarray, tolerance: tuple[float, float], fraction: float
) -> np.ndarray:
    """Which of a sweep's returns (``points_base``, sweep_to_base's order) are garbage: none if
    at most ``fraction`` of them stand alone in their scan line (lone_returns; a clean sweep
    has about 0.1 %), else the lone ones and those left without SUPPORT others nearby."""
    lone = np.concatenate([lone_returns(s, *tolerance) for s in scans] or [np.zeros(0, bool)])
    if not len(lone) or lone.mean() <= fraction:
        return np.zeros(len(lone), bool)
    kept = points_base[~lone]
    neighbours = cKDTree(kept).query_ball_point(kept, SUPPORT_RADIUS, return_length=True) - 1
    garbage = lone.copy()
    garbage[~lone] = neighbours < SUPPORT
    return garbage


def sweep_to_base(scans: Sequence[LaserScan], T_base_tilt: np.ndarray) -> np.ndarray:
    """All scans of one sweep in the robot's base frame."""
    parts = [se3.transform_points(T_base_tilt @ T_tilt_laser(s.tilt), scan_points(s)) for s in scans]
    return np.vstack(parts) if parts else np.zeros((0, 3))


def levelling(roll: float, pitch: float) -> np.ndarray:
    """Rotation from the base frame to the gravity-aligned frame with the robot's heading."""
    return rotations.rot_y(pitch) @ rotations.rot_x(roll)


def level(points_base: np.ndarray, roll: float, pitch: float) -> np.ndarray:
    return points_base @ levelling(roll, pitch).T


def horizontal_slice(points_level: np.ndarray, sensor_height: float, band: float) -> np.ndarray:
    """(M,2) x, y of the levelled points within ``band`` of the plane z = ``sensor_height``."""
    keep = np.abs(points_level[:, 2] - sensor_height) <= band
    return points_level[keep, :2]


def crop_box(points: np.ndarray, T_frame_box: np.ndarray, half_extents: Sequence[float]) -> np.ndarray:
    """Drop the points inside a box (e.g. the robot's own body or the other robot)."""
    local = se3.transform_points(se3.inverse(T_frame_box), points)
    inside = np.all(np.abs(local) <= np.asarray(half_extents), axis=1)
    return points[~inside]
