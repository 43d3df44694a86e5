"""Where the sensors and the panel sit on a robot (SE(3) in base_link); shared by the simulator
and the estimator so that both use the same mounting from the configuration.

base_link sits on the ground plane under the tracks' centre (x forward, y left, z up).
"""

from __future__ import annotations

import numpy as np

from .config import PanelConfig, PlatformConfig
from .geometry import rotations, se3


def T_base_tilt(platform: PlatformConfig) -> np.ndarray:
    return se3.from_rt(np.eye(3), platform.laser_mount)


def T_tilt_laser(tilt: float) -> np.ndarray:
    """The tilt joint turns about -y, so a positive angle raises the scan plane."""
    return se3.from_rt(rotations.rot_y(-tilt), np.zeros(3))


def T_base_panel(panel: PanelConfig) -> np.ndarray:
    return se3.from_rt(np.eye(3), (panel.offset_x, 0.0, panel.centre_height))


def T_base_imu(platform: PlatformConfig) -> np.ndarray:
    return se3.from_rt(np.eye(3), platform.imu_mount)


def body_half_extents(platform: PlatformConfig, margin: float) -> tuple[float, float, float]:
    """Half sizes of the box around a robot (base frame) whose returns are its own body."""
    return (platform.length / 2 + margin, platform.width / 2 + margin, 1.0)
