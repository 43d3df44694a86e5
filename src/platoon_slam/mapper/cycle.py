"""The streaming mapper: one platoon cycle at a time (what the robots will run online).

Per cycle (paper Sec. 3.2-3.4):
1. find the panel in the follower's step-1 scan -> the lead's pose (Eqs. 1-2);
2. find it in the step-2 scan -> the follower's pose (Eqs. 3-4);
3. assemble the lead's sweep, level it with the IMU, cut the horizontal slice;
4. register: (platoon-icp) ICP the slice to the previous one, seeded with the platoon estimate,
   and update both robots from the result; (6-DoF graph) the sweep in 3D to the previous one;
5. place the sweep in the map.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import nullcontext
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np

from .. import mounts
from ..config import MappingConfig
from ..datasets.cycles import Cycle
from ..geometry import se2, se3
from ..mapping.blocks import BlockMap
from ..mapping.point_map import PointMap, voxel_downsample
from ..platoon import estimator
from ..platoon.meter import PanelMeter
from ..registration.icp2d import ICPResult, icp2d, usable
from .behind import BehindSteps
from .dead_reckoning import dead_reckoning
from .follower_sweeps import FollowerSweeps
from .estimate import CycleEstimate, CycleFaults, CycleMeasurements, CyclePoses, Snapshot
from .initial_values import place_online
from .methods import method_of
from .registrar import Registrar, register_sweep
from .state import MapperState
from .steps import OdometrySteps, PanelSteps, Steps
from .sweep import Sweep, prepare

log = logging.getLogger(__name__)


class PlatoonMapper:
    """The estimator, one cycle at a time. The world frame is the lead's pose at cycle 0.

    With ``online`` (the 6-DoF graph only) every cycle also updates the factor graph with
    iSAM2, so after each cycle every pose so far is the current optimum (the estimates already
    returned are updated in place) and the next cycle starts from it; ``snapshot()`` gives the
    map and trajectories at any time.

    With ``background`` (the batch 6-DoF graph) the 3D registrations run on two worker
    threads while the next cycles are read and measured; they are in the estimates after
    ``finish()``.

    ``behind``: a longer platoon's followers behind ``cfg.follower``, in order (each measures
    the robot ahead of it; behind.py)."""

    def __init__(self, cfg: MappingConfig, online: bool = False, background: bool = False, behind: Sequence[str] = ()):
        self.cfg = cfg
        self.method = method_of(cfg)
        self.online = None
        # The graph's map, in blocks of sweeps (the other methods place each scan as it comes).
        self.blocks = BlockMap(cfg.voxel, cfg.block_cycles)
        self._open_estimates: list[CycleEstimate] = []  # the open block's
        self._position = 0  # the next cycle's position among the mapped ones
        if online:
            if not self.method.six_dof:
                raise ValueError("the online form is the 6-DoF graph's (method: graph, graph.dof: 6)")
            from ..graph.platoon_graph3d import OnlineGraph3D

            self.online = OnlineGraph3D(cfg.graph, cfg.icp, cfg.registration, self.blocks)
        # Snapshots read the blocks from another thread: they change under the graph's lock.
        self._blocks_lock = self.online.lock if self.online is not None else nullcontext()
        self.T_base_tilt = mounts.T_base_tilt(cfg.platform)
        meter = PanelMeter(cfg)
        self.steps = PanelSteps(cfg, meter, self.method.graph) if self.method.panels else OdometrySteps(cfg, meter)
        robots = [cfg.lead, cfg.follower, *behind]
        self.behind = BehindSteps(cfg, meter, robots, wheels_only=not self.method.panels)
        self.map = PointMap(cfg.voxel)
        self.state = MapperState()
        self._registrar = Registrar(cfg.registration, background and not online, keep=not online)
        self.follower_sweeps = FollowerSweeps(cfg)  # where every robot sweeps (the 6-DoF graph)

    def process(self, cycle: Cycle) -> CycleEstimate:
        started = time.perf_counter()
        state, method = self.state, self.method
        first = state.T_world_follower is None
        follower_guessed = not first and state.last_T_F_L2 is None  # it moved by dead reckoning last cycle
        T_lead_prev = state.T_world_lead.copy()
        steps = self.steps.first(cycle, state) if first else self.steps.next(cycle, state, follower_guessed)
        behind = self.behind.measure(cycle, state)
        crops = self.behind.crops(behind, state)
        sweep = prepare(cycle, self.cfg, self.T_base_tilt, state.T_F_L_prime, crops)
        icp_result, used = None, False
        if method.slice_icp and state.prev_slice is not None:
            icp_result, used = self._icp_update(sweep.slice, state.prev_slice, T_lead_prev)
        if method.height_from_pitch and state.prev_pitch is not None and not first:
            step = np.linalg.norm(se2.to_xytheta(se2.inverse(T_lead_prev) @ state.T_world_lead)[:2])
            state.z -= step * math.sin(0.5 * (sweep.pitch + state.prev_pitch))  # nose-down pitch is positive
        assert state.T_world_follower is not None  # placed by the steps
        state.T_world_lead = se2.normalize(state.T_world_lead)
        state.T_world_follower = se2.normalize(state.T_world_follower)
        state.prev_pitch, state.prev_slice = sweep.pitch, sweep.slice
        estimate = self._estimate(cycle, steps, sweep, icp_result, used, first, follower_guessed)
        estimate.measured.follower_crop = state.T_F_L_prime
        estimate.measured.behind, estimate.measured.behind_crops = behind, crops
        estimate.poses.behind = self.behind.place(cycle, state, behind)
        estimate.faults.robots_lost = self.behind.lost(cycle)
        state.prev_odom, state.prev_yaw, state.prev_stamp = dict(cycle.odometry), dict(cycle.imu_yaw), cycle.stamp
        self._place(cycle, estimate, sweep)
        self._position += 1
        estimate.seconds = time.perf_counter() - started
        return estimate

    def _estimate(
        self,
        cycle: Cycle,
        steps: Steps,
        sweep: Sweep,
        icp_result: Optional[ICPResult],
        used: bool,
        first: bool,
        follower_guessed: bool,
    ) -> CycleEstimate:
        """The cycle's estimate, with everything the steps noticed."""
        cfg, state = self.cfg, self.state
        assert state.T_world_follower is not None
        dead_reckoned = {}  # only the graph's optional odometry factors use it
        if self.method.odometry_factors and not first:
            dead_reckoned = {
                "lead": dead_reckoning(cycle, state, cfg.lead),
                "follower": dead_reckoning(cycle, state, cfg.follower),
            }
        measured = CycleMeasurements(
            steps.T_F_L_1,
            steps.T_F_L_2,
            icp_result,
            used,
            roll_pitch=cycle.lead_roll_pitch,  # None: no IMU, no factor
            follower_roll_pitch=cycle.follower_roll_pitch,
            level_roll_pitch=(sweep.roll, sweep.pitch),
            imu_samples={
                "lead": cycle.imu_samples.get(cfg.lead, 1),
                "follower": cycle.imu_samples.get(cfg.follower, 1),
            },
            follower_icp=steps.follower_icp,
            dead_reckoned={r: d for r, d in dead_reckoned.items() if d is not None},
            odometry=dict(cycle.odometry_poses),
            gyro_turns={
                role: cycle.gyro_turns[name]
                for role, name in (("lead", cfg.lead), ("follower", cfg.follower))
                if name in cycle.gyro_turns
            },
        )
        faults = CycleFaults(
            panels_refused=steps.refused,
            stale_scans=steps.stale,
            skipped_scans=dict(cycle.skipped_scans),
            garbage_returns=sweep.garbage,
            imu_stuck=list(cycle.imu_stuck),
            imu_jumped=list(cycle.imu_jumped),
            wheel_slip=steps.slip,
            seed_dead_reckoned=not first and (steps.T_F_L_1 is None or follower_guessed),
        )
        poses = CyclePoses(state.T_world_lead.copy(), state.T_world_follower.copy(), state.z)
        return CycleEstimate(cycle.index, cycle.stamp, poses, measured, faults, stamp_ns=cycle.stamp_ns)

    def _place(self, cycle: Cycle, estimate: CycleEstimate, sweep: Sweep) -> None:
        """Step 5: the sweep into the map, or (the graph) into its blocks, registered first."""
        if not self.method.graph:  # the graph's map is built after optimisation, from its blocks
            self.map.add(self._to_world(sweep.level))
            return
        self.steps.keep_follower_scan(cycle, self.state)
        with self._blocks_lock:
            self.blocks.add(self._position, voxel_downsample(sweep.points_base, self.cfg.voxel), sweep.slice)
            self._open_estimates.append(estimate)
        if self.method.six_dof:  # in the background, this waits while the registrations are AHEAD cycles behind
            register_sweep(self._registrar, estimate, sweep.points_base, self.state)
            if cycle.follower_sweeps and self.online is None:
                self.follower_sweeps.tie(cycle, estimate, self._position, self._registrar)
        if self.online is not None:
            self._update_online(estimate)
        if self.blocks.ready():
            self._close_block()

    def _close_block(self) -> None:
        """The open block merged, once its registrations are done."""
        self._registrar.settle()
        with self._blocks_lock:
            self.blocks.close(self._open_estimates)
            self._open_estimates = []

    def _update_online(self, estimate: CycleEstimate) -> None:
        """iSAM2 with this cycle; the platoon chain then continues from the optimum."""
        online = self.online
        assert online is not None
        estimate.poses.set3(*place_online(estimate, online.cycles))
        online.add(estimate)
        state, poses = self.state, estimate.poses
        state.T_world_lead, state.T_world_follower = poses.T_world_lead.copy(), poses.T_world_follower.copy()
        state.z, state.prev_T3 = poses.z_lead, poses.T3_world_lead
        for name, T in poses.behind.items():
            state.behind[name].T_world = T.copy()

    def snapshot(self) -> Snapshot:
        """The poses so far and the map rebuilt from them (online form). It may be called from
        another thread while ``process`` runs: the poses are copied under the graph's lock, as
        one optimum, and the map is built from the copies without holding up the mapper."""
        if self.online is None:
            raise ValueError("snapshot() needs the online form (PlatoonMapper(cfg, online=True))")
        with self.online.lock:
            cycles = self.online.cycles
            lead = np.array([c.poses.T3_world_lead for c in cycles]).reshape(-1, 4, 4)
            follower = np.array([c.poses.T3_world_follower for c in cycles]).reshape(-1, 4, 4)
            stamps = np.array([c.stamp for c in cycles])
            blocks = replace(self.blocks, blocks=list(self.blocks.blocks), open=list(self.blocks.open))
        return Snapshot(stamps, lead, follower, blocks.map(lead))

    def recall_sweep(self, cycle: Cycle, estimate: CycleEstimate) -> None:
        """A cycle mapped before the checkpoint this run resumed from: its sweep prepared again,
        as it was then, for the neighbourhood registrations."""
        if self._registrar.kept is not None and self.method.six_dof:
            m = estimate.measured
            sweep = prepare(cycle, self.cfg, self.T_base_tilt, m.follower_crop, m.behind_crops)
            self._registrar.keep(estimate.index, sweep.points_base)

    def sweep_clouds(self, cycles: list) -> Optional[list]:
        """Each cycle's prepared sweep as kept for the neighbourhood registrations (None where
        it has none); None when none were kept."""
        kept = self._registrar.kept
        return None if kept is None else [kept.get(c.index) for c in cycles]

    def finish(self) -> None:
        """Wait for the background registrations, end their threads and close the last
        block; cycles processed after it are registered in turn."""
        self._registrar.finish()
        self._close_block()

    def checkpoint(self) -> dict:
        """What a checkpoint carries (formats/checkpoint.py), once the background registrations so
        far are done (their results are in the estimates a checkpoint stores)."""
        self._registrar.settle()
        return {"state": self.state, "last_sweeps": self._registrar.last_sweeps, "open_block": list(self.blocks.open)}

    @property
    def map_parts(self) -> list:
        """What the map is made of so far, in order (a checkpoint writes each once): the
        graph's closed blocks, else each placed scan."""
        return self.blocks.blocks if self.method.graph else self.map.parts

    def restore(self, carried: dict, map_parts: list, cycles: list[CycleEstimate]) -> None:
        """Carry on from a checkpoint (``cycles``: the estimates it kept): the next cycle is
        processed as if none had stopped."""
        self.state = carried["state"]
        if self.method.graph:
            self.blocks.restore(map_parts, carried["open_block"])
        else:
            self.map.restore(map_parts)
        self._registrar.restore(carried["last_sweeps"])
        self._open_estimates = [cycles[position] for position, _, _ in self.blocks.open]
        self._position = len(cycles)

    def _icp_update(
        self, slice_: np.ndarray, prev_slice: np.ndarray, T_lead_prev: np.ndarray
    ) -> tuple[ICPResult, bool]:
        """Sec. 3.3-3.4: ICP seeded with the platoon estimate; both robots follow its result."""
        state = self.state
        seed = se2.inverse(T_lead_prev) @ state.T_world_lead
        result = icp2d(slice_, prev_slice, seed, self.cfg.icp)
        if not usable(result, seed, self.cfg.icp):
            jump = se2.to_xytheta(se2.inverse(seed) @ result.T)
            log.info(
                "ICP not used (converged=%s, fitness=%.2f, correction %.2f m %.1f deg)",
                result.converged,
                result.fitness,
                np.hypot(jump[0], jump[1]),
                math.degrees(jump[2]),
            )
            return result, False
        correction = T_lead_prev @ result.T @ se2.inverse(state.T_world_lead)
        state.T_world_lead = T_lead_prev @ result.T
        if state.T_F_L_prime is not None:
            state.T_world_follower = estimator.step2_follower(state.T_world_lead, state.T_F_L_prime)
        else:
            state.T_world_follower = correction @ state.T_world_follower
        return result, True

    def _to_world(self, level: np.ndarray) -> np.ndarray:
        x, y, th = se2.to_xytheta(self.state.T_world_lead)
        return se3.transform_points(se3.from_xyz_rpy(x, y, self.state.z, 0.0, 0.0, th), level)
