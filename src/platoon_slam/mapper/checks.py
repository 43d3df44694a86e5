"""The checks that keep a faulty measurement out of the estimate: a scan sent again, a follower
that should have stood still, a panel heading the gyros contradict, wheels that slipped, and
each gyro's drift learnt from the panels."""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..config import ICPConfig, MappingConfig
from ..geometry import se2
from ..platoon.error_model import panel_sigmas
from ..registration.icp2d import icp2d
from ..types import LaserScan

log = logging.getLogger(__name__)
REPEAT_MEMORY = 20  # follower scans remembered to notice one sent again
GYRO_SAMPLES = 100  # the gyro drift is the mean of this many panel-measured turns, at most
# Wheels saying a step was more than this many times (plus 0.1 m) what the panels measured, or
# less than a this-th, is logged as slip or a robot that did not move: on simulated sand the
# ordinary slip reaches twice the step now and then (tracks slip 25 +- 10 %, more on a turn).
SLIP_RATIO, SLIP_TOLERANCE_M = 2.5, 0.10
# A standing follower's consecutive scans register within 5 cm and 0.2 degrees of each other
# (simulated hallway and tube); a stale scan a cycle old, 0.07-2.3 m and up to 6.5 degrees
# (0.56 m or more but for the 0.07, a repeat, after 15 iterations, as after 60: 4 x cheaper).
STILL_M, STILL_RAD, STILL_ITERATIONS = 0.15, math.radians(1.0), 15


@dataclass
class RepeatedScans:
    """Whether a follower scan's ranges are exactly those of one of its recent scans: a laser's
    noise never returns the same ranges twice, so it is a stale scan sent again (a driver's
    buffer, a relay), whose panel is where the lead was then. Such a panel passes the gyro check
    (the platoon's gait repeats) but is a step off: on a simulated hallway five of them cost the
    loop closure (0.79 m against 0.003 m)."""

    digests: list[str] = field(default_factory=list)  # of the last REPEAT_MEMORY scans' ranges

    def seen(self, scan: Optional[LaserScan]) -> bool:
        """Whether ``scan`` repeats a recent one; it is remembered either way."""
        if scan is None:
            return False
        digest = hashlib.blake2b(np.ascontiguousarray(scan.ranges).tobytes(), digest_size=16).hexdigest()
        seen = digest in self.digests
        self.digests = (self.digests + [digest])[-REPEAT_MEMORY:]
        return seen


@dataclass
class HeadingGate:
    """A panel measurement's relative heading against the last accepted one and the turns both
    robots' gyros made since, within ``detector.max_turn_sigmas`` of their combined sigma (panel
    error model; gyro per robot step). A false detection (a wall face taken for the panel, a line
    fitted across its corner) is off by tens of degrees. Measuring against the last *accepted*
    one, however many steps back, keeps a false detection after a missed panel from becoming the
    reference. Without gyro readings everything agrees. An accepted measurement becomes the
    reference."""

    T_F_L: Optional[np.ndarray] = None  # the last accepted panel measurement
    yaw_lead: Optional[float] = None  # both robots' gyro yaws when it was taken
    yaw_follower: Optional[float] = None
    motions: int = 0  # robot steps (each robot's move is one) since

    def accept(self, T_F_L: np.ndarray, yaw_lead: Optional[float], yaw_follower: Optional[float]) -> None:
        self.T_F_L, self.yaw_lead, self.yaw_follower, self.motions = T_F_L, yaw_lead, yaw_follower, 0

    def moved(self) -> None:
        self.motions += 1

    def refusal(
        self, T_F_L: np.ndarray, yaw_lead: Optional[float], yaw_follower: Optional[float], cfg: MappingConfig
    ) -> Optional[tuple[float, float]]:
        """None where the measurement agrees (it is accepted), else how far off it is and the
        sigma it was held to (rad)."""
        if (
            self.T_F_L is None
            or yaw_lead is None
            or yaw_follower is None
            or self.yaw_lead is None
            or self.yaw_follower is None
        ):
            self.accept(T_F_L, yaw_lead, yaw_follower)
            return None
        gyro = (yaw_lead - self.yaw_lead) - (yaw_follower - self.yaw_follower)
        change = se2.to_xytheta(T_F_L)[2] - se2.to_xytheta(self.T_F_L)[2]  # of the lead seen from the follower
        off = abs(float(se2.wrap_angle(change - gyro)))
        graph = cfg.graph
        sigma = math.hypot(
            panel_sigmas(graph.panel, T_F_L)[1],
            panel_sigmas(graph.panel, self.T_F_L)[1],
            math.radians(graph.imu.gyro_sigma_deg) * math.sqrt(max(self.motions, 1)),
        )
        if off <= cfg.detector.max_turn_sigmas * sigma:
            self.accept(T_F_L, yaw_lead, yaw_follower)
            return None
        return off, sigma


@dataclass
class GyroDrift:
    """Each gyro's yaw drift rate (rad/s), as the running mean of its turn minus the panels'
    over the steps they measured: an AHRS yaw underground drifts at a near-constant rate
    (simulated: 1 degree a minute, 1 sigma), which dead reckoning then takes out."""

    rate: dict[str, float] = field(default_factory=dict)  # robot -> rad/s
    samples: dict[str, int] = field(default_factory=dict)

    def learn(self, robot: str, yaw_now: float, yaw_before: float, panels_step: np.ndarray, dt: float) -> None:
        """One step the panels measured: the gyro's yaws at its ends, over ``dt`` seconds."""
        rate = float(se2.wrap_angle(yaw_now - yaw_before - se2.to_xytheta(panels_step)[2])) / dt
        n = min(self.samples.get(robot, 0), GYRO_SAMPLES - 1)
        self.rate[robot] = (n * self.rate.get(robot, 0.0) + rate) / (n + 1)
        self.samples[robot] = n + 1

    def drift(self, robot: str, dt: float) -> float:
        """The yaw the robot's gyro drifts in ``dt`` seconds (rad)."""
        return self.rate.get(robot, 0.0) * dt


def wheel_slip(wheels_step: Optional[np.ndarray], panels_step: np.ndarray) -> Optional[tuple[float, float]]:
    """(wheels', panels' step length in m) where a robot's wheel odometry disagrees with the step
    the panels measured: tracks spinning in sand, or a robot that did not move when told to."""
    if wheels_step is None:
        return None
    wheels = float(np.hypot(*wheels_step[:2, 2]))
    panels = float(np.hypot(*panels_step[:2, 2]))
    if wheels > SLIP_RATIO * panels + SLIP_TOLERANCE_M or SLIP_RATIO * wheels + SLIP_TOLERANCE_M < panels:
        return wheels, panels
    return None


class StoodStill:
    """Whether the follower's step-1 scan sees the walls where its step-2 scan of the cycle
    before did, as it must: the follower stood still in between, only the lead moved. A scan
    from elsewhere (stale: its panel is where the lead was then) registers away from where it
    stands. Without enough wall in common (or a scan before) it cannot tell."""

    def __init__(self, icp: ICPConfig):
        self.icp = icp.model_copy(update={"iterations": min(STILL_ITERATIONS, icp.iterations)})

    def moved(self, points: Optional[np.ndarray], before: Optional[np.ndarray]) -> Optional[tuple[float, float]]:
        """None where the follower stood still (or it cannot tell), else how far the walls
        moved between the two scans (m, rad)."""
        if points is None or before is None:
            return None
        result = icp2d(points, before, np.eye(3), self.icp)
        x, y, th = se2.to_xytheta(result.T)
        if result.fitness < self.icp.min_fitness or (math.hypot(x, y) <= STILL_M and abs(th) <= STILL_RAD):
            return None
        return math.hypot(x, y), th
