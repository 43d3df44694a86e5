"""Mapping a recording: map_recording(path, config) -> MappingResult."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .. import config as cfgmod
from ..config import MappingConfig
from ..datasets import Recording
from ..datasets.cycles import platoon_order, read_ahead
from ..datasets.gyro import GyroTurn
from ..errors import RecordingError, StartPanelMissing
from ..formats.checkpoint import Checkpointer, identity
from ..mapping.blocks import Block
from ..mapping.point_map import voxel_downsample
from ..progress import Progress, silent
from ..registration.icp2d import ICPResult
from ..registration.icp3d import Registration3D
from .checks import GyroDrift, HeadingGate, RepeatedScans
from .cycle import PlatoonMapper
from .estimate import CycleEstimate, CycleFaults, CycleMeasurements, CyclePoses, FollowerMeasured, MappingResult
from .initial_values import follow_registrations
from .follower_sweeps import SweepTie
from .state import FollowerState, MapperState

log = logging.getLogger(__name__)


# The record types a checkpoint holds (it rebuilds no other).
RECORD_TYPES = (
    CycleEstimate,
    CyclePoses,
    CycleMeasurements,
    CycleFaults,
    FollowerMeasured,
    FollowerState,
    SweepTie,
    ICPResult,
    Registration3D,
    GyroTurn,
    Block,
    MapperState,
    HeadingGate,
    GyroDrift,
    RepeatedScans,
)


def map_recording(
    path: Path | str,
    cfg: MappingConfig = MappingConfig(),
    on_cycle: Callable[[CycleEstimate], None] = lambda c: None,
    checkpoints: Optional[Path] = None,
    resume: bool = False,
    progress: Progress = silent,
) -> MappingResult:
    """Map a recording with the configured method (sensor topics only, never ground truth).
    With ``checkpoints`` (a folder), the run is saved there every ``cfg.checkpoint_every``
    cycles; with ``resume`` as well, it carries on from the last save (formats/checkpoint.py).
    ``progress`` hears of each phase: the cycles by the recording's seconds mapped (its span is
    in its summary; counting cycles first would read it all once more), then the graph's."""
    started = time.perf_counter()
    with Recording(path, cfg.topics) as rec:
        first, span = rec.start_time, max(rec.end_time - rec.start_time, 1e-9)
        robots = platoon_order(rec.topics(), cfg.lead, cfg.follower)
        recovered = rec.recovered
    if robots[1] != cfg.follower:
        log.info("a platoon of %d robots: %s", len(robots), ", ".join(robots))
        cfg = cfg.model_copy(update={"follower": robots[1]})
    result = MappingResult(cfg, behind=robots[2:], recovered=recovered)

    def mapped(estimate: CycleEstimate) -> None:
        on_cycle(estimate)
        progress(
            "mapping (seconds of the recording)",
            min(estimate.stamp - first, span),
            span,
            f"{len(result.cycles)} cycles",
        )

    mapper = PlatoonMapper(cfg, background=True, behind=result.behind)
    saver = None
    if checkpoints is not None:
        saver = Checkpointer(checkpoints, identity(Path(path), cfgmod.dump(cfg)), RECORD_TYPES)
    skipped = _resume(saver, mapper, result, mapped) if saver is not None and resume else 0
    skipped = _map_cycles(Path(path), mapper, result, mapped, saver, skipped)
    mapper.finish()
    if not result.cycles and skipped:
        raise RecordingError(
            f"{path}: the panel is not in the follower's first scan of any of {skipped} cycles; "
            "the follower's start pose cannot be known"
        )
    if not result.cycles:
        raise RecordingError(f"{path}: no complete platoon cycle found")
    result.stage_seconds["cycles"] = time.perf_counter() - started
    _solve_and_build_map(result, mapper, progress)
    result.seconds = time.perf_counter() - started
    log.info(
        "mapped in %.1f s (%s)",
        result.seconds,
        ", ".join(f"{name} {seconds:.1f} s" for name, seconds in result.stage_seconds.items()),
    )
    return result


def _resume(
    saver: Checkpointer, mapper: PlatoonMapper, result: MappingResult, mapped: Callable[[CycleEstimate], None]
) -> int:
    """The run so far from the last checkpoint; how many cycles it skipped at the start."""
    result.cycles, parts, carried = saver.load()
    mapper.restore(carried, parts, result.cycles)
    log.info("resuming with %d cycles from %s", len(result.cycles), saver.folder)
    for estimate in result.cycles:
        mapped(estimate)
    return carried["skipped"]


def _map_cycles(
    path: Path,
    mapper: PlatoonMapper,
    result: MappingResult,
    mapped: Callable[[CycleEstimate], None],
    saver: Optional[Checkpointer],
    skipped: int,
) -> int:
    """Every cycle after the checkpoint's (if any) through the mapper, checkpointed as it goes;
    how many cycles before the follower first saw the panel were skipped. A recording that
    breaks off ends the run with what was mapped (``result.stopped`` says why)."""
    cfg = mapper.cfg
    done = {c.index: c for c in result.cycles}  # mapped before the checkpoint
    last = result.cycles[-1].index if result.cycles else -1
    try:
        for cycle in read_ahead(path, cfg.lead, cfg.follower, topics=cfg.topics, behind=result.behind):
            result.odometry_frames.update(cycle.odometry_frames)
            if cycle.index <= last:  # before the checkpoint: its sweep is needed again, nothing else
                if cycle.index in done:
                    mapper.recall_sweep(cycle, done[cycle.index])
                continue
            if not cycle.sweep and not result.cycles:  # the map starts with a sweep
                log.warning("cycle %d has no lead sweep; skipped", cycle.index)
                continue
            try:
                estimate = mapper.process(cycle)
            except StartPanelMissing as err:
                if result.cycles:
                    raise
                # Documented fallback: the map starts at the first cycle the panel is seen.
                log.warning("%s; the map starts at a later cycle", err)
                skipped += 1
                continue
            result.cycles.append(estimate)
            mapped(estimate)
            if saver is not None and len(result.cycles) % cfg.checkpoint_every == 0:
                saver.save(result.cycles, mapper.map_parts, {**mapper.checkpoint(), "skipped": skipped})
    except RecordingError as err:
        if not result.cycles:
            raise
        # Keep what was mapped: the caller writes it and reports why the run stopped.
        result.stopped = str(err)
        log.error("mapping stopped after %d cycles: %s", len(result.cycles), err)
    return skipped


def _pose_of(result: MappingResult, position: int, robot: str):
    """A follower's solved SE(3) pose at the cycle at ``position`` (None where it was lost)."""
    c = result.cycles[position]
    if robot in c.faults.robots_lost:
        return None
    return c.poses.T3_world_follower if robot == result.config.follower else c.poses.behind3.get(robot)


def _solve_and_build_map(result: MappingResult, mapper: PlatoonMapper, progress: Progress) -> None:
    """The graph solved (its methods) and the map built from the final poses."""
    stage = time.perf_counter()
    cfg, method = mapper.cfg, mapper.method
    if method.graph:
        if method.six_dof:
            from ..graph.platoon_graph3d import optimize_cycles_3d

            for c in result.cycles:
                c.poses.set3(*c.lifted())
                c.poses.set3_behind(c.lifted_behind())
            follow_registrations(result.cycles)
            solved = optimize_cycles_3d(
                result.cycles,
                cfg.graph,
                cfg.icp,
                cfg.registration,
                mapper.blocks,
                progress,
                mapper.sweep_clouds(result.cycles),
                mapper.follower_sweeps.kept,
            )
        else:
            from ..graph.platoon_graph import optimize_cycles

            solved = optimize_cycles(result.cycles, cfg.graph, cfg.icp, mapper.blocks.slice_in, progress)
        result.loop_closures, result.end_position_covariance, result.pose_graph = solved
        result.stage_seconds["graph"] = time.perf_counter() - stage
        stage = time.perf_counter()
        progress("building the map", 0, None)
        result.cloud = mapper.blocks.map(
            [c.poses.T3_world_lead if c.poses.T3_world_lead is not None else c.lifted()[0] for c in result.cycles]
        )
        if mapper.follower_sweeps.clouds:  # every robot swept: the followers' sweeps at their solved poses
            followers = mapper.follower_sweeps.map_points(lambda k, robot: _pose_of(result, k, robot))
            result.cloud = voxel_downsample(np.vstack([result.cloud, followers]), cfg.voxel)
    else:
        result.cloud = mapper.map.points()
    result.stage_seconds["map"] = time.perf_counter() - stage
