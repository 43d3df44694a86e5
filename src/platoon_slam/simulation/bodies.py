"""Robot meshes in base_link: the Jaguar Lite's body, the laser head and the target panel
(the mounts themselves are in ``platoon_slam.mounts``)."""

from __future__ import annotations

import trimesh

from ..config import PanelConfig, PlatformConfig
from ..mounts import T_base_panel

BODY_CLEARANCE = 0.02  # ground clearance of the hull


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
