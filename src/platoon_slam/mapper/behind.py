"""A longer platoon's followers behind the first: each measures the robot ahead of it as the
first follower measures the lead (Eqs. 1-4), pair after pair down the chain.

Step 1 (this follower, standing, sees the robot ahead after that one moved) ties the two
robots' steps together in the graph; step 2 (seen again after this one moved) places it. A
follower whose step-2 panel is missed moves by dead reckoning; at the start, without a
panel, it is assumed ``ASSUMED_GAP`` behind the robot ahead (logged)."""

from __future__ import annotations

import logging
from typing import Optional

import numpy as np

from ..config import MappingConfig
from ..datasets.cycles import Cycle, FollowerReadings
from ..geometry import se2
from ..platoon import estimator
from ..platoon.meter import PanelMeter
from .dead_reckoning import dead_reckoning, wheel_step
from .estimate import FollowerMeasured
from .state import FollowerState, MapperState

log = logging.getLogger(__name__)
ASSUMED_GAP = se2.from_xytheta(1.0, 0.0, 0.0)  # T_this_ahead of a follower never seen to start with


class BehindSteps:
    """Steps 1 and 2 of the followers behind the first (``robots``: the platoon in order, lead
    first). With ``wheels_only`` (the odometry method) they move by their wheels alone, the
    panel placing them only at the start."""

    def __init__(self, cfg: MappingConfig, meter: PanelMeter, robots: list[str], wheels_only: bool):
        self.cfg, self.meter, self.wheels_only = cfg, meter, wheels_only
        self.robots = robots
        self.missed: set[str] = set()  # the followers found lost so far

    def chain(self, cycle: Cycle) -> list[tuple[str, str]]:
        """(the robot ahead, the follower) for each follower behind the first that took part in
        the cycle, each measuring the nearest robot ahead still there (a lost one has no phases)."""
        present = [self.robots[0]] + [r for r in self.robots[1:] if not cycle.missing(r)]
        return [(present[i - 1], name) for i, name in enumerate(present) if name in self.robots[2:]]

    def lost(self, cycle: Cycle) -> list[str]:
        """The followers that took no part in the cycle, each logged when it is first missed."""
        lost = [r for r in self.robots[1:] if cycle.missing(r)]
        for robot in sorted(set(lost) - self.missed, key=self.robots.index):
            log.warning("cycle %d: %s is lost (no phases of its own from here); mapped without it", cycle.index, robot)
        self.missed |= set(lost)
        return lost

    def _poses(self, cycle: Cycle, state: MapperState) -> dict[str, np.ndarray]:
        """The poses so far this cycle of the lead and the first follower (if it took part)."""
        poses = {self.robots[0]: state.T_world_lead}
        if state.T_world_follower is not None and not cycle.missing(self.robots[1]):
            poses[self.robots[1]] = state.T_world_follower
        return poses

    def measure(self, cycle: Cycle, state: MapperState) -> dict[str, FollowerMeasured]:
        """Each follower's panel measurements of the robot ahead, searched near where the
        estimate so far puts it."""
        measured: dict[str, FollowerMeasured] = {}
        poses = self._poses(cycle, state)
        for ahead, name in self.chain(cycle):
            readings = cycle.behind.get(name, FollowerReadings())
            m = FollowerMeasured(ahead, roll_pitch=readings.roll_pitch, imu_samples=max(readings.imu_samples, 1))
            m.position, m.ahead_position = self.robots.index(name), self.robots.index(ahead)
            m.gyro_turn = cycle.gyro_turns.get(name)
            ahead_pose = poses.get(ahead)
            was = state.behind.get(name)
            if was is None:
                # At the start, lined up: the panel a gap ahead, else the best one in view.
                m.T_2 = self._measure(readings.panel_scan_2, ASSUMED_GAP)
                if m.T_2 is None:
                    m.T_2 = self.meter.measure(readings.panel_scan_2, None)
            else:
                predicted = None if ahead_pose is None else se2.inverse(was.T_world) @ ahead_pose
                m.T_1 = self._checked(cycle, state, name, m, 1, self._measure(readings.panel_scan_1, predicted))
                m.T_2 = self._checked(cycle, state, name, m, 2, self._measure(readings.panel_scan_2, was.T_prime))
                m.dead_reckoned = dead_reckoning(cycle, state, name)
            measured[name] = m
            if ahead_pose is not None:
                poses[name] = self._placed(cycle, state, name, m, ahead_pose)
        return measured

    def _measure(self, scan, predicted: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """The robot ahead's panel, near where it should be and nowhere else: the panels of the
        robots further ahead may be in view too (round a bend the one ahead's may not), a metre
        or so beyond it, as far as the meter's wider search reaches."""
        return self.meter.measure(scan, predicted, widen=predicted is None)

    def _checked(
        self, cycle: Cycle, state: MapperState, name: str, m: FollowerMeasured, step: int, T: Optional[np.ndarray]
    ) -> Optional[np.ndarray]:
        """A panel measurement held to the gyros' turns since the follower's last accepted one
        (checks.HeadingGate): at a bend it may see the panel of a robot further ahead, or a wall,
        where the one ahead left its view. None where it is refused (logged, counted)."""
        gate = state.behind[name].heading
        yaw_this = (cycle.imu_yaw if step == 2 else state.prev_yaw).get(name)
        refusal = None if T is None else gate.refusal(T, cycle.imu_yaw.get(m.ahead), yaw_this, self.cfg)
        gate.moved()  # the robot ahead moved before step 1, this one before step 2
        if refusal is None:
            return T
        log.warning(
            "cycle %d: %s's step-%d panel measurement of %s refused: the turn it implies is %.1f deg off the "
            "gyros' (%.0f sigma)",
            cycle.index,
            name,
            step,
            m.ahead,
            np.degrees(refusal[0]),
            refusal[0] / refusal[1],
        )
        m.refused += 1
        return None

    def crops(self, measured: dict[str, FollowerMeasured], state: MapperState) -> list[np.ndarray]:
        """Where each follower behind the first stands seen from the lead, as T_this_lead (the
        lead's sweep drops its returns): the chain of the latest step-2 measurements."""
        if state.T_F_L_prime is None:
            return []
        T_lead = {self.robots[0]: np.eye(3), self.robots[1]: se2.inverse(state.T_F_L_prime)}  # T_lead_robot
        for name, m in measured.items():
            T_lead[name] = T_lead[m.ahead] @ se2.inverse(_latest(m, state.behind.get(name)))
        return [se2.inverse(T_lead[name]) for name in measured]

    def place(self, cycle: Cycle, state: MapperState, measured: dict[str, FollowerMeasured]) -> dict[str, np.ndarray]:
        """Each follower placed behind the robot ahead, from the first follower's final pose
        this cycle; the state carries them on. Returns their SE(2) poses."""
        known = self._poses(cycle, state)
        poses = {}
        for name, m in measured.items():
            T = self._placed(cycle, state, name, m, known[m.ahead], log_fallback=True)
            was = state.behind.get(name)
            T_prime = _latest(m, was)
            if was is None:
                was = state.behind[name] = FollowerState(T, T_prime)
                if m.T_2 is not None:
                    was.heading.accept(m.T_2, cycle.imu_yaw.get(m.ahead), cycle.imu_yaw.get(name))
            was.T_world, was.T_prime = T, T_prime
            poses[name] = known[name] = T.copy()
        return poses

    def _placed(
        self,
        cycle: Cycle,
        state: MapperState,
        name: str,
        m: FollowerMeasured,
        ahead_pose: np.ndarray,
        log_fallback: bool = False,
    ) -> np.ndarray:
        """Where the follower ``name`` ended its move: seen in step 2 behind the robot ahead
        (at ``ahead_pose``), else by dead reckoning (the odometry method: by its wheels)."""
        was = state.behind.get(name)
        if was is None:
            if m.T_2 is None and log_fallback:
                log.warning("cycle %d: no panel in %s's first scan; assumed 1 m behind %s", cycle.index, name, m.ahead)
            return se2.normalize(estimator.step2_follower(ahead_pose, m.T_2 if m.T_2 is not None else ASSUMED_GAP))
        if self.wheels_only:
            return se2.normalize(was.T_world @ _or_still(wheel_step(cycle, state, name)))
        if m.T_2 is not None:
            return se2.normalize(estimator.step2_follower(ahead_pose, m.T_2))
        if log_fallback:
            log.warning("cycle %d: no panel measurement in %s's step 2; it moved by dead reckoning", cycle.index, name)
        return se2.normalize(was.T_world @ _or_still(m.dead_reckoned))


def _latest(m: FollowerMeasured, was: Optional[FollowerState]) -> np.ndarray:
    """The follower's latest step-2 measurement of the robot ahead: this cycle's, else the one
    before, else the assumed gap."""
    if m.T_2 is not None:
        return m.T_2
    return was.T_prime if was is not None else ASSUMED_GAP


def _or_still(step: Optional[np.ndarray]) -> np.ndarray:
    return np.eye(3) if step is None else step
