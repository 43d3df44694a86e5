"""Robot geometry in base_link: the Jaguar Lite's body, the laser head and the target panel.

base_link sits on the ground plane under the tracks' centre (x forward, y left, z up).
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..config import PanelConfig, PlatformConfig
from ..geometry import rotations, se3

BODY_CLEARANCE = 0.02  # ground clearance of the hull


def T_base_tilt(platform: PlatformConfig) -> np.ndarray:
    return se3.from_rt(np.eye(3), platform.laser_mount)


def T_tilt_laser(tilt: float) -> np.ndarray:
    """The tilt joint turns about -y, so a positive angle raises the scan plane."""
    return se3.from_rt(rotations.rot_y(-tilt), np.zeros(3))


def T_base_panel(panel: PanelConfig) -> np.ndarray:
    return se3.from_rt(np.eye(3), (panel.offset_x, 0.0, panel.centre_height))


def T_base_imu(platform: PlatformConfig) -> np.ndarray:
    return se3.from_rt(np.eye(3), platform.imu_mount)


def body_mesh(platform: PlatformConfig) -> trimesh.Trimesh:
    h = platform.body_height
    return trimesh.creation.box(
        extents=(platform.length, platform.width, h - BODY_CLEARANCE),
        transform=trimesh.transformations.translation_matrix((0.0, 0.0, BODY_CLEARANCE + (h - BODY_CLEARANCE) / 2)),
    )


def laser_head_mesh(platform: PlatformConfig) -> trimesh.Trimesh:
    """The laser and its servo: a small block under the tilt axis (not seen by its own laser)."""
    x, y, z = platform.laser_mount
    top = z - 0.03
    return trimesh.creation.box(
        extents=(0.06, 0.06, top - platform.body_height),
        transform=trimesh.transformations.translation_matrix((x, y, (top + platform.body_height) / 2)),
    )


def panel_mesh(panel: PanelConfig) -> trimesh.Trimesh:
    """A thin plate facing -x, centred on the panel frame."""
    return trimesh.creation.box(extents=(0.01, panel.width, panel.height), transform=T_base_panel(panel))
