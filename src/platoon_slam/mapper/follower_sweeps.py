"""The followers' own sweeps, where every robot sweeps (`platoon.sweepers: all`): each registered in
3D to the lead's sweep taken nearest to where the follower now stands (a cycle or two back), an
inter-robot constraint the panels' chain lacks, and placed in the map at the follower's pose.

Registered in the background with the lead's registrations (their thread pool), each waiting on
the lead's prepared sweep it registers to."""

from __future__ import annotations

import logging
from collections import OrderedDict
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from .. import mounts
from ..config import MappingConfig
from ..datasets.cycles import Cycle
from ..geometry import se3
from ..mapping.point_map import voxel_downsample
from ..registration.icp3d import Cloud3D, Registration3D, register3d
from ..registration.neighbourhood import compact
from ..sensors import tilt_scan
from .estimate import CycleEstimate

log = logging.getLogger(__name__)
RECENT = 4  # the lead's sweeps a follower's may be registered to: this many cycles back at most
TIES = 2  # each follower sweep registered to this many of them, the nearest


@dataclass
class SweepTie:
    """A follower's sweep registered to the lead's sweep at an earlier (or the same) cycle."""

    earlier: int  # the lead's cycle, by its position among the mapped cycles
    registration: Registration3D  # T_lead(earlier)_follower


class FollowerSweeps:
    """Each follower sweep prepared, registered to the nearest recent lead sweep, and kept (in
    its own frame, thinned) for the map."""

    def __init__(self, cfg: MappingConfig):
        self.cfg = cfg
        self.T_base_tilt = mounts.T_base_tilt(cfg.platform)
        self.recent: OrderedDict[int, tuple[np.ndarray, Future]] = OrderedDict()  # position -> (lead pose, cloud)
        self.clouds: list[tuple[int, str, np.ndarray]] = []  # (position, robot, points in its base frame)
        self.kept: dict[tuple[int, str], Cloud3D] = {}  # (position, robot) -> prepared, for the neighbourhood fits

    def tie(self, cycle: Cycle, estimate: CycleEstimate, position: int, registrar) -> None:
        """The cycle's follower sweeps registered (by ``registrar``'s threads) to the lead's
        nearest, the lead's own sweep of the cycle among them."""
        cfg = self.cfg
        lead, follower = estimate.lifted()
        poses = {cfg.lead: lead, **({} if cycle.missing(cfg.follower) else {cfg.follower: follower})}
        poses.update(estimate.lifted_behind())
        if registrar.latest is not None:
            self.lead_swept(position, lead, registrar.latest)
        self.add(position, estimate, cycle.follower_sweeps, poses, registrar.submit)

    def lead_swept(self, position: int, T3_lead: np.ndarray, cloud: Future) -> None:
        """The lead's sweep at ``position``, prepared (or being prepared) by the registrar."""
        self.recent[position] = (T3_lead, cloud)
        while len(self.recent) > RECENT:
            self.recent.popitem(last=False)

    def add(self, position: int, estimate: CycleEstimate, sweeps: dict, poses: dict, run) -> None:
        """The cycle's follower sweeps (robot -> scans), with every robot's pose (robot -> SE(3),
        the platoon's estimate; a follower without one is left out); ``run(fn, *args)`` runs a
        registration, in the background or at once."""
        for robot, scans in sweeps.items():
            if robot not in poses or not scans:
                continue
            points = self._prepared(scans, poses[robot], [T for name, T in poses.items() if name != robot])
            self.clouds.append((position, robot, voxel_downsample(points, self.cfg.voxel)))
            ties = [
                (earlier, cloud, se3.inverse(T_lead) @ poses[robot])
                for earlier, (T_lead, cloud) in self._nearest(poses[robot])
            ]
            run(_register, estimate, robot, points, ties, self.cfg, self.kept, (position, robot))

    def _prepared(self, scans: list, T_world_this: np.ndarray, others: list[np.ndarray]) -> np.ndarray:
        """The sweep in its robot's base frame without its own body and the robots near it."""
        points = tilt_scan.sweep_to_base(scans, self.T_base_tilt)
        m = self.cfg.self_filter_margin
        half = mounts.body_half_extents(self.cfg.platform, m)
        panel = se3.from_rt(np.eye(3), (self.cfg.panel.offset_x, 0.0, 0.0))
        for T_world_other in [T_world_this, *others]:
            T = se3.inverse(T_world_this) @ T_world_other
            points = tilt_scan.crop_box(points, T, half)
            points = tilt_scan.crop_box(points, T @ panel, (0.05 + m, self.cfg.panel.width / 2 + m, 1.0))
        return points

    def _nearest(self, pose: np.ndarray) -> list[tuple[int, tuple[np.ndarray, Future]]]:
        """The recent lead sweeps taken nearest to ``pose`` (``TIES`` of them): the follower
        stands between two of the lead's stops, and registered to both its sweep measures the
        lead's step between them a second time, independently of the lead's own registration."""
        by_distance = sorted(
            self.recent.items(), key=lambda item: float(np.linalg.norm(item[1][0][:3, 3] - pose[:3, 3]))
        )
        return by_distance[:TIES]

    def map_points(self, poses) -> np.ndarray:
        """The follower sweeps placed at ``poses(position, robot)`` (SE(3); None: left out)."""
        parts = []
        for position, robot, points in self.clouds:
            T = poses(position, robot)
            if T is not None:
                parts.append(se3.transform_points(T, points))
        return np.vstack(parts) if parts else np.zeros((0, 3))


def _register(
    estimate: CycleEstimate, robot: str, points: np.ndarray, ties: list, cfg: MappingConfig, kept: dict, where
) -> None:
    """One follower sweep prepared (kept, compact, at ``where``) and registered to each of the
    lead's sweeps in ``ties`` (position, its prepared cloud, the seed); the usable ones are kept
    in the estimate."""
    reg_cfg = cfg.registration
    cloud = Cloud3D.prepare(points, reg_cfg, 1)
    if (small := compact(cloud)) is not None:
        kept[where] = small
    for earlier, lead_cloud, seed in ties:
        reg = register3d(cloud, lead_cloud.result(), seed, reg_cfg)
        if reg.usable(seed, reg_cfg):
            estimate.measured.sweep_ties.setdefault(robot, []).append(SweepTie(earlier, reg))
            continue
        moved_m, moved_deg = reg.correction(seed)
        log.info(
            "cycle %d: %s's sweep not tied to the lead's %d (fitness %.2f, correction %.2f m %.1f deg)",
            estimate.index,
            robot,
            earlier,
            reg.fitness,
            moved_m,
            moved_deg,
        )
