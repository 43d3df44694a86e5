"""A map folder read back, whatever mode wrote it: the platoon's (lead.tum, follower.tum), a
single robot's 2D map (robot.tum, and reference.tum where the log had reference poses) or the
stop-and-go 3D mode's (scanner.tum). `mesh`, `export`, `view` and `evaluate` take any of them
through this one reader.

The mode is the manifest's (or summary.json's); a folder from before either recorded it is
known by its trajectory files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .. import config as cfgmod
from ..errors import PlatoonSlamError
from ..formats import manifest, pointcloud, tum
from ..modes.result import COOPERATIVE, PLATOON, SINGLE_ROBOT, STOP_AND_GO

_BY_FILE = {"lead.tum": PLATOON, "robot.tum": SINGLE_ROBOT, "scanner.tum": STOP_AND_GO, "robot1.tum": COOPERATIVE}


@dataclass
class MapFolder:
    path: Path
    mode: str
    cloud: np.ndarray  # (N, 3); z = 0 in a 2D map
    trajectories: dict  # name -> (stamps, (N, 4, 4) poses); the scanning one first
    sensors: np.ndarray  # (N, 3) where each scan was taken from: the beams' origins
    floor: np.ndarray  # (M, 3) where the robots (or the scanner) stood: what the floor plan's band is above
    band: tuple[float, float]  # the floor plan's slice, metres above ``floor``
    body: Optional[tuple[float, float]]  # robots' half size and height up to the laser (free though no beam crossed it)
    closures: list = field(default_factory=list)  # (earlier, later, accepted) between the scanning poses
    summary: dict = field(default_factory=dict)
    config: Optional[cfgmod.MappingConfig] = None  # the platoon's mapping configuration
    reference: Optional[tuple] = None  # (stamps, poses) the log gave with its scans (2D logs)

    @property
    def flat(self) -> bool:
        """A 2D map: every point on the plane."""
        return bool(len(self.cloud)) and float(np.ptp(self.cloud[:, 2])) < 1e-9

    @property
    def scanner(self) -> str:
        return next(iter(self.trajectories))


def mode_of(folder: Path) -> str:
    known = manifest.read(folder).get("mode") or _summary(folder).get("mode")
    if known in (PLATOON, SINGLE_ROBOT, STOP_AND_GO, COOPERATIVE):
        return known
    for name, mode in _BY_FILE.items():
        if (folder / name).is_file():
            return mode
    raise PlatoonSlamError(
        f"{folder}: not a map folder (no manifest.json, summary.json or trajectory such as lead.tum, "
        "robot.tum or scanner.tum; `platoon-slam map` writes one)"
    )


def read(folder: Path | str) -> MapFolder:
    """The map folder at ``folder``; a missing file is named."""
    folder = Path(folder)
    if not folder.is_dir():
        raise PlatoonSlamError(f"{folder}: no such map folder")
    mode = mode_of(folder)
    if mode == COOPERATIVE:
        raise PlatoonSlamError(f"{folder}: cooperative localisation's trajectories (robotK.tum), no map")
    cloud = pointcloud.read_ply(_need(folder, "map.ply"))
    summary = _summary(folder)
    if mode == PLATOON:
        return _platoon(folder, cloud, summary)
    # One robot, or a bare scanner: the beams start at its poses, its floor plan is the slice
    # about its own height (a 2D map's points lie at it).
    name = "robot" if mode == SINGLE_ROBOT else "scanner"
    stamps, poses = _trajectory(folder, f"{name}.tum")
    reference = _trajectory(folder, "reference.tum") if (folder / "reference.tum").is_file() else None
    return MapFolder(
        folder,
        mode,
        cloud,
        {name: (stamps, poses)},
        poses[:, :3, 3],
        poses[:, :3, 3],
        (-0.5, 0.5),
        None,
        _closures(summary),
        summary,
        reference=reference,
    )


def _platoon(folder: Path, cloud: np.ndarray, summary: dict) -> MapFolder:
    from ..mounts import T_base_tilt

    path = folder / "config.yaml"  # the robots' names and mounts; the defaults' where it is missing
    cfg = cfgmod.validate_mapping(cfgmod.read_yaml(path), str(path)) if path.is_file() else cfgmod.MappingConfig()
    robots = summary.get("robots", [cfg.lead, cfg.follower])  # a longer platoon's summary names them all
    trajectories = {robot: _trajectory(folder, f"{robot}.tum") for robot in robots}
    lead = trajectories[cfg.lead][1]
    p = cfg.platform  # the bodies up to the laser: space the robots filled, no beam crossed
    return MapFolder(
        folder,
        PLATOON,
        cloud,
        trajectories,
        (lead @ T_base_tilt(p))[:, :3, 3],
        np.vstack([poses[:, :3, 3] for _, poses in trajectories.values()]),
        (0.15, 1.0),
        (max(p.length, p.width) / 2, p.laser_mount[2]),
        _closures(summary),
        summary,
        cfg,
    )


def _need(folder: Path, name: str) -> Path:
    path = folder / name
    if not path.is_file():
        raise PlatoonSlamError(f"{path}: not found (expected in a `platoon-slam map` output folder)")
    return path


def _trajectory(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(stamps in nanoseconds, poses); a 3DTK folder's scanner.tum is stamped with scan numbers."""
    return tum.read(_need(folder, name), nanoseconds=True)


def _summary(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise PlatoonSlamError(f"{path}: not readable JSON ({err})") from None


def _closures(summary: dict) -> list[tuple[int, int, bool]]:
    """The loop closures summary.json lists, as (earlier, later, accepted): the platoon and 2D
    modes list every candidate, the stop-and-go mode the accepted pairs."""
    found = summary.get("loop_closures") or []
    if isinstance(found, dict):
        return [(int(a), int(b), True) for a, b in found.get("accepted", [])]
    return [(int(c["earlier"]), int(c["later"]), bool(c["accepted"])) for c in found]
