"""Steps 1 and 2 of a cycle: where the lead and then the follower moved (paper Sec. 3.2,
Eqs. 1-4), each panel measurement checked, dead reckoning where one is missing or refused;
or, for the odometry method, the wheels alone."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..config import MappingConfig
from ..datasets.cycles import Cycle
from ..errors import RecordingError, StartPanelMissing
from ..geometry import se2
from ..platoon import estimator
from ..platoon.meter import PanelMeter
from ..registration.icp2d import ICPResult, icp2d, usable
from ..sensors import tilt_scan
from ..types import LaserScan
from .checks import REPEAT_MEMORY, StoodStill, wheel_slip
from .dead_reckoning import dead_reckoning, wheel_step
from .state import MapperState

log = logging.getLogger(__name__)
LEAD_CLEARANCE_M = 1.0  # the follower's scan odometry leaves out this radius around the lead


@dataclass
class Steps:
    """What steps 1 and 2 measured and noticed."""

    T_F_L_1: Optional[np.ndarray] = None  # step-1 panel measurement (None: not found or refused)
    T_F_L_2: Optional[np.ndarray] = None  # step-2 panel measurement
    refused: int = 0  # panel detections refused because the gyro contradicts them
    stale: list = field(default_factory=list)  # steps whose follower scan was stale
    slip: dict = field(default_factory=dict)  # robot -> (wheels', panels' step in m) where they disagree
    follower_icp: Optional[ICPResult] = None  # the follower's step from its own scans (no step-2 panel)


class OdometrySteps:
    """Both robots moved by their wheel odometry; the panel only places the follower at the start."""

    def __init__(self, cfg: MappingConfig, meter: PanelMeter):
        self.cfg, self.meter = cfg, meter

    def first(self, cycle: Cycle, state: MapperState) -> Steps:
        T_F_L = self.meter.measure(cycle.panel_scan_2, None)
        # The follower's start relative to the lead: from the panel if seen, else unknown
        # (assumed 1 m behind, logged), since wheel odometry has no relative information.
        if T_F_L is None:
            log.warning("cycle %d: no panel at the start; follower assumed 1 m behind the lead", cycle.index)
            T_F_L = se2.from_xytheta(1.0, 0.0, 0.0)
        state.T_world_follower = estimator.step2_follower(state.T_world_lead, T_F_L)
        return Steps()

    def next(self, cycle: Cycle, state: MapperState, follower_guessed: bool) -> Steps:
        for robot in (self.cfg.lead, self.cfg.follower):
            delta = wheel_step(cycle, state, robot)
            if delta is None:
                raise RecordingError(
                    f"cycle {cycle.index}: no wheel odometry for {robot}; the odometry method needs /{robot}/odom"
                )
            if robot == self.cfg.lead:
                state.T_world_lead = state.T_world_lead @ delta
            else:
                state.T_world_follower = state.T_world_follower @ delta
        return Steps()

    def keep_follower_scan(self, cycle: Cycle, state: MapperState) -> None:
        """Nothing: the wheels need no scans."""


class PanelSteps:
    """Eqs. (1)-(4), each measurement checked (a stale scan, a follower that moved when it
    should have stood still, a heading the gyros contradict), falling back to dead reckoning
    (logged) where a panel is missing or refused. With ``follower_scans`` the follower's own
    scans give its step where a panel was missed, and its step-2 scans are kept for the
    stood-still check."""

    def __init__(self, cfg: MappingConfig, meter: PanelMeter, follower_scans: bool):
        self.cfg, self.meter, self.follower_scans = cfg, meter, follower_scans
        self.stood_still = StoodStill(cfg.icp)

    def first(self, cycle: Cycle, state: MapperState) -> Steps:
        for scan in (cycle.panel_scan_1, cycle.panel_scan_2):
            state.repeats.seen(scan)  # remembered
        T_F_L = self.meter.measure(cycle.panel_scan_2, None)
        if T_F_L is None:
            raise StartPanelMissing(
                f"cycle {cycle.index}: the panel is not in the follower's first scan; "
                "the follower's start pose cannot be known"
            )
        state.T_F_L_prime = state.last_T_F_L2 = T_F_L
        state.heading.accept(T_F_L, *self.yaws_at(cycle, state, 2))
        state.T_world_follower = estimator.step2_follower(state.T_world_lead, T_F_L)
        return Steps(T_F_L_2=T_F_L)

    def next(self, cycle: Cycle, state: MapperState, follower_guessed: bool) -> Steps:
        T_lead_prev, T_follower_prev = state.T_world_lead.copy(), state.T_world_follower
        assert T_follower_prev is not None  # placed by the first cycle
        steps = Steps(stale=self._stale(cycle, state))
        steps.T_F_L_1 = self._step1(cycle, state, steps)
        steps.T_F_L_2 = self._step2(cycle, state, steps)
        steps.stale.sort()
        m1, m2 = steps.T_F_L_1, steps.T_F_L_2
        measured = self._measured_steps(
            state,
            T_lead_prev if m1 is not None and not follower_guessed else None,
            T_follower_prev if m1 is not None and m2 is not None else None,
        )
        steps.slip = self._wheel_slip(cycle, state, measured)
        self._calibrate_gyros(cycle, state, measured)
        if (m1 is None or m2 is None) and self.follower_scans:
            steps.follower_icp = self._follower_scan_odometry(cycle, state, T_follower_prev)
        if steps.follower_icp is not None and m1 is None and m2 is not None:
            # No step-1 panel: the follower's own step, and the lead seen from where it ended.
            state.T_world_lead = state.T_world_follower @ m2
        return steps

    def keep_follower_scan(self, cycle: Cycle, state: MapperState) -> None:
        """The follower's step-2 scan, for the next cycle's checks and scan odometry."""
        if self.follower_scans:
            state.prev_follower_scan = self.scan_points(cycle.panel_scan_2, state.T_F_L_prime)

    def _stale(self, cycle: Cycle, state: MapperState) -> list:
        stale = [step for step, scan in ((1, cycle.panel_scan_1), (2, cycle.panel_scan_2)) if state.repeats.seen(scan)]
        for step in stale:
            log.warning(
                "cycle %d: the follower's step-%d scan repeats one of its last %d exactly (a stale scan sent "
                "again: its panel is where the lead was then); left out",
                cycle.index,
                step,
                REPEAT_MEMORY,
            )
        return stale

    def _step1(self, cycle: Cycle, state: MapperState, steps: Steps) -> Optional[np.ndarray]:
        """The lead's move, seen by the standing follower (Eqs. 1-2)."""
        predicted = None
        lead_delta = wheel_step(cycle, state, self.cfg.lead)
        if lead_delta is not None and state.T_F_L_prime is not None:
            predicted = state.T_F_L_prime @ lead_delta
        T_F_L = self.meter.measure(None if 1 in steps.stale else cycle.panel_scan_1, predicted)
        if T_F_L is not None and not self._follower_stood_still(cycle, state, T_F_L):
            T_F_L = None
            steps.stale.append(1)
        if T_F_L is not None and not self._heading_agrees(cycle, state, 1, T_F_L):
            T_F_L, steps.refused = None, steps.refused + 1
        if T_F_L is not None:
            assert state.T_world_follower is not None
            state.T_world_lead = estimator.step1_lead(state.T_world_follower, T_F_L)
        else:
            if not cycle.missing(self.cfg.follower):  # a lost follower is said once (behind.py)
                log.warning("cycle %d: no panel measurement in step 1; lead moved by dead reckoning", cycle.index)
            fallback = dead_reckoning(cycle, state, self.cfg.lead)
            state.T_world_lead = state.T_world_lead @ (fallback if fallback is not None else np.eye(3))
        state.heading.moved()
        return T_F_L

    def _step2(self, cycle: Cycle, state: MapperState, steps: Steps) -> Optional[np.ndarray]:
        """The follower's move, seeing the standing lead (Eqs. 3-4)."""
        T_F_L2 = self.meter.measure(None if 2 in steps.stale else cycle.panel_scan_2, state.T_F_L_prime)
        if T_F_L2 is not None and not self._heading_agrees(cycle, state, 2, T_F_L2):
            T_F_L2, steps.refused = None, steps.refused + 1
        if T_F_L2 is not None:
            state.T_F_L_prime = T_F_L2
            state.T_world_follower = estimator.step2_follower(state.T_world_lead, T_F_L2)
        else:
            if not cycle.missing(self.cfg.follower):
                log.warning("cycle %d: no panel measurement in step 2; follower moved by dead reckoning", cycle.index)
            delta = dead_reckoning(cycle, state, self.cfg.follower)
            assert state.T_world_follower is not None
            state.T_world_follower = state.T_world_follower @ (delta if delta is not None else np.eye(3))
        state.heading.moved()
        state.last_T_F_L2 = T_F_L2
        return T_F_L2

    def scan_points(self, scan: Optional[LaserScan], *leads: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """A follower scan as (N,2) points in its base frame without the lead: a disc around
        each of ``leads`` (T_follower_lead; None ones skipped). What the follower's own scan
        odometry and the stood-still check match."""
        if scan is None:
            return None
        points = se2.transform_points(self.meter.T_base_laser2d, tilt_scan.scan_points(scan)[:, :2])
        for where in leads:
            if where is not None:
                points = points[np.linalg.norm(points - where[:2, 2], axis=1) > LEAD_CLEARANCE_M]
        return points

    def _follower_stood_still(self, cycle: Cycle, state: MapperState, T_F_L: np.ndarray) -> bool:
        # Without the lead where it is now and where it stood in the scan before.
        points = self.scan_points(cycle.panel_scan_1, T_F_L, state.T_F_L_prime)
        moved = self.stood_still.moved(points, state.prev_follower_scan)
        if moved is None:
            return True
        log.warning(
            "cycle %d: the follower's step-1 scan sees the walls %.2f m, %.1f deg from where its scan before "
            "did, though it stood still (a stale or misplaced scan); its panel is left out",
            cycle.index,
            moved[0],
            np.degrees(moved[1]),
        )
        return False

    def yaws_at(self, cycle: Cycle, state: MapperState, step: int) -> tuple[Optional[float], Optional[float]]:
        """The lead's and follower's gyro yaw when the step's panel scan is taken: in step 1
        the lead has moved and the follower not yet."""
        follower = (cycle.imu_yaw if step == 2 else state.prev_yaw).get(self.cfg.follower)
        return cycle.imu_yaw.get(self.cfg.lead), follower

    def _heading_agrees(self, cycle: Cycle, state: MapperState, step: int, T_F_L: np.ndarray) -> bool:
        refusal = state.heading.refusal(T_F_L, *self.yaws_at(cycle, state, step), self.cfg)
        if refusal is None:
            return True
        off, sigma = refusal
        log.warning(
            "cycle %d: step-%d panel measurement refused: the turn it implies is %.1f deg off the gyros' "
            "(%.0f sigma; against the panel %d robot steps before)",
            cycle.index,
            step,
            np.degrees(off),
            off / sigma,
            state.heading.motions,
        )
        return False

    def _follower_scan_odometry(
        self, cycle: Cycle, state: MapperState, T_follower_prev: np.ndarray
    ) -> Optional[ICPResult]:
        """The follower's step where a panel was missed: its step-2 scan (the walls around it;
        the panel's sector may be blind) registered to the previous cycle's, seeded with dead
        reckoning. Used, and logged, where it settles with enough overlap near the seed."""
        points = self.scan_points(cycle.panel_scan_2, state.T_F_L_prime)
        if points is None or state.prev_follower_scan is None:
            return None
        seed = se2.inverse(T_follower_prev) @ state.T_world_follower
        icp = self.cfg.icp
        result = icp2d(points, state.prev_follower_scan, seed, icp)
        settled = result.converged or result.last_step < self.cfg.icp.settled_step  # creeping along a tube
        if not usable(result, seed, icp, self.cfg.registration.dead_reckoning_factor, settled):
            return None
        jump = se2.to_xytheta(se2.inverse(seed) @ result.T)
        log.info(
            "cycle %d: the follower's step from its own scans (%.2f m from dead reckoning)",
            cycle.index,
            float(np.hypot(jump[0], jump[1])),
        )
        state.T_world_follower = T_follower_prev @ result.T
        return result

    def _measured_steps(
        self, state: MapperState, T_lead_prev: Optional[np.ndarray], T_follower_prev: Optional[np.ndarray]
    ) -> list:
        """(role, robot, SE(2) step) of each robot whose step this cycle the panels pinned at
        both ends (given its pose before the cycle where they did)."""
        return [
            (role, name, se2.inverse(before) @ after)
            for role, name, before, after in (
                ("lead", self.cfg.lead, T_lead_prev, state.T_world_lead),
                ("follower", self.cfg.follower, T_follower_prev, state.T_world_follower),
            )
            if before is not None
        ]

    def _calibrate_gyros(self, cycle: Cycle, state: MapperState, measured: list) -> None:
        dt = cycle.stamp - state.prev_stamp
        for _, name, step in measured:
            now, before = cycle.imu_yaw.get(name), state.prev_yaw.get(name)
            if now is not None and before is not None and dt > 0:
                state.gyro.learn(name, now, before, step, dt)

    def _wheel_slip(self, cycle: Cycle, state: MapperState, measured: list) -> dict:
        """Each robot whose wheels disagree with the panels (logged; the panels' step is the one used)."""
        slip = {}
        for role, name, step in measured:
            found = wheel_slip(wheel_step(cycle, state, name), step)
            if found is not None:
                log.warning(
                    "cycle %d: the %s's wheels say it moved %.2f m, the panels %.2f m (slip, or it did not "
                    "move when told)",
                    cycle.index,
                    role,
                    *found,
                )
                slip[role] = found
        return slip
