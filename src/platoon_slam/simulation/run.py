"""simulate(config, out) -> SimulationResult: build the world, run the platoon, write the bag."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..config import SimulationConfig
from ..errors import WorldError
from ..formats.bag_writer import BagRecorder
from ..platoon import procedure
from .guide import CentrelineGuide
from .simulator import PlatoonSimulator, SimRobot
from .worlds import World, build_world

log = logging.getLogger(__name__)


@dataclass
class SimulationResult:
    path: Path
    world: World
    cycles: int  # lead 3D scans, the initial one included
    messages: dict[str, int]
    duration_s: float  # simulated time
    wall_time_s: float
    platoon_log: list[dict] = field(default_factory=list)

    @property
    def violations(self) -> list[dict]:
        """Panel scans outside the separation / angle limits, or with the panel not in view."""
        return [e for e in self.platoon_log if not e["within_limits"] or e["panel_beams"] == 0]


def planned_cycles(world: World, cfg: SimulationConfig) -> int:
    """Lead 3D scans a run will take (for progress bars): cycle 0 plus one per lead step."""
    guide = CentrelineGuide(world.centreline, world.closed, cfg.platoon, lambda i: (0.0, 0.0, 0.0))
    steps = 0
    while guide.lead_motion() is not None:
        steps += 1
    if cfg.platoon.cycles is not None:
        steps = min(steps, cfg.platoon.cycles)
    return steps + 1


def simulate(
    cfg: SimulationConfig,
    out: Path,
    world: Optional[World] = None,
    on_cycle: Callable[[int], None] = lambda cycle: None,
    compression: Optional[str] = None,
) -> SimulationResult:
    """Simulate the platoon procedure in the configured world and record it to ``out``
    (``compression``: the MCAP's chunks, "zstd" by default or "none")."""
    started = time.perf_counter()
    world = world or build_world(cfg.world, cfg.world_seed)
    seeds = np.random.SeedSequence([cfg.seed, 0x51A7])
    with BagRecorder(out, compression=compression or "zstd") as rec:
        sim = PlatoonSimulator(cfg, world, rec, seeds)
        try:
            guide = CentrelineGuide(world.centreline, world.closed, cfg.platoon, sim.true_pose2d)
        except ValueError as err:
            raise WorldError(str(err)) from None
        z0 = world.centreline[0, 2]
        for index, (x, y, yaw) in enumerate(guide.start_poses(world.start_yaw)):
            sim.place(index, x, y, yaw, z0)
        sim.publish_static()
        sim.tick()
        robots = [SimRobot(sim, i) for i in range(len(sim.robots))]
        cycles = procedure.run(
            robots,
            guide,
            sim,
            sweep_tilts=sim.robots[0].servo.sweep(),
            panel_tilt=np.radians(cfg.servo.panel_scan_tilt_deg),
            max_cycles=cfg.platoon.cycles,
            on_cycle=lambda report: on_cycle(report.cycle),
            sweepers=cfg.platoon.sweepers,
        )
    result = SimulationResult(
        Path(out), world, cycles, dict(rec.counts), sim.t, time.perf_counter() - started, sim.platoon_log
    )
    log.info("simulated %d cycles in %.1f s (%d messages)", cycles, result.wall_time_s, sum(rec.counts.values()))
    return result
