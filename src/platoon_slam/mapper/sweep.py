"""The lead's sweep made ready for the map (paper Sec. 3.3): garbage returns and the robots'
own bodies dropped, levelled with the IMU, and its horizontal slice cut."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .. import mounts
from ..config import MappingConfig
from ..datasets.cycles import Cycle
from ..geometry import se2, se3
from ..sensors import tilt_scan

log = logging.getLogger(__name__)


@dataclass
class Sweep:
    points_base: np.ndarray  # the lead's base frame
    level: np.ndarray  # levelled: the base frame turned by the roll and pitch it was levelled with
    slice: np.ndarray  # the horizontal slice at the laser's height, (N, 2)
    roll: float
    pitch: float
    garbage: int  # returns dropped as garbage


def prepare(
    cycle: Cycle,
    cfg: MappingConfig,
    T_base_tilt: np.ndarray,
    T_F_L: Optional[np.ndarray],
    behind: Sequence[np.ndarray] = (),
) -> Sweep:
    """The cycle's sweep; ``T_F_L`` (the latest step-2 measurement) says where the follower is,
    ``behind`` where the followers behind it are (each T_this_lead)."""
    points_base, garbage = without_garbage(cycle, cfg, T_base_tilt)
    points_base = without_robots(points_base, cfg, T_F_L)
    for T_this_lead in behind:
        points_base = without_robots(points_base, cfg, T_this_lead, own=False)
    # Without the sweep's attitude (a spike), the reading when it began levels it.
    roll, pitch = cycle.lead_roll_pitch or cycle.imu_roll_pitch.get(cfg.lead) or (0.0, 0.0)
    level = tilt_scan.level(points_base, roll, pitch)
    sensor_height = (tilt_scan.levelling(roll, pitch) @ T_base_tilt[:3, 3])[2]
    return Sweep(
        points_base, level, tilt_scan.horizontal_slice(level, sensor_height, cfg.slice_band), roll, pitch, garbage
    )


def without_garbage(cycle: Cycle, cfg: MappingConfig, T_base_tilt: np.ndarray) -> tuple[np.ndarray, int]:
    """The lead's sweep in its base frame, and how many returns were dropped as garbage
    (tilt_scan.garbage_returns; below ``garbage_fraction`` of lone returns the sweep is
    kept whole and the robust registration copes)."""
    points = tilt_scan.sweep_to_base(cycle.sweep, T_base_tilt)
    garbage = tilt_scan.garbage_returns(cycle.sweep, points, cfg.lone_tolerance, cfg.garbage_fraction)
    if not garbage.any():
        return points, 0
    log.warning(
        "cycle %d: %.0f %% of the lead sweep's returns are garbage (dust, a failing laser: they agree "
        "with neither neighbour, or with nothing else nearby); dropped",
        cycle.index,
        100 * garbage.mean(),
    )
    return points[~garbage], int(garbage.sum())


def without_robots(
    points_base: np.ndarray, cfg: MappingConfig, T_F_L: Optional[np.ndarray], own: bool = True
) -> np.ndarray:
    """Drop returns from the follower at ``T_F_L`` and, with ``own``, from the lead's own body
    and panel."""
    m = cfg.self_filter_margin
    half = mounts.body_half_extents(cfg.platform, m)
    if own:
        points_base = tilt_scan.crop_box(points_base, np.eye(4), half)
        panel_box = se3.from_rt(np.eye(3), (cfg.panel.offset_x, 0.0, 0.0))
        points_base = tilt_scan.crop_box(points_base, panel_box, (0.05 + m, cfg.panel.width / 2 + m, 1.0))
    if T_F_L is not None:
        x, y, th = se2.to_xytheta(se2.inverse(T_F_L))
        points_base = tilt_scan.crop_box(points_base, se3.from_xyz_rpy(x, y, 0.0, 0.0, 0.0, th), half)
    return points_base
