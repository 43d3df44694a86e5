"""The paper's 3-step platoon cycle (Sec. 3.1), driving any robots that satisfy ``Robot``.

1. The lead moves a set distance; each follower takes a stationary scan of the panel ahead.
2. Each follower moves to just behind the robot ahead and scans the panel again.
3. The lead takes a stationary 3D scan (a sweep of 2D scans at tilt steps); with ``sweepers``
   "all" each follower takes one too, before the lead.

The procedure only calls the ``Robot`` methods and reports phases, so a driver for real
robots replaces the simulated one without touching it. Where to go comes from a ``Guide``
(the simulator's follows the world's centreline; a real mission's is an operator or planner).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Callable, Iterable, Optional, Protocol, Sequence

from ..types import EncoderReading, ImuSample, LaserScan


class Phase(str, Enum):
    LEAD_MOVE = "lead_move"
    FOLLOWER_SCAN_1 = "follower_scan_1"  # step 1: panel seen after the robot ahead moved
    FOLLOWER_MOVE = "follower_move"
    FOLLOWER_SCAN_2 = "follower_scan_2"  # step 2: panel seen after this follower moved
    FOLLOWER_3D_SCAN = "follower_3d_scan"  # step 3, where every robot sweeps: before the lead's
    LEAD_3D_SCAN = "lead_3d_scan"


class Robot(Protocol):
    name: str

    def move(self, distance: float) -> None: ...
    def turn(self, angle: float) -> None: ...
    def scan(self, tilt: float) -> LaserScan: ...
    def sweep(self, tilts: Iterable[float]) -> list[LaserScan]: ...  # standing: a 3D scan
    def read_imu(self) -> Optional[ImuSample]: ...  # None before its first reading
    def read_encoders(self) -> EncoderReading: ...


@dataclass(frozen=True)
class Motion:
    """Turn in place by ``turn`` (rad, counter-clockwise), then drive ``distance`` (m)."""

    turn: float
    distance: float


class Guide(Protocol):
    def lead_motion(self) -> Optional[Motion]:
        """The lead's next step, or None when the path is done."""

    def follower_motion(self, index: int) -> Motion:
        """Motion taking follower ``index`` to just behind the robot ahead of it."""

    def face_ahead(self, index: int) -> float:
        """Turn that points follower ``index`` at the robot ahead (panel in view)."""


class PhaseSink(Protocol):
    def phase(self, cycle: int, phase: Phase, robot: str, event: str) -> None: ...


@dataclass
class CycleReport:
    cycle: int
    panel_scans: list[LaserScan]
    sweep: list[LaserScan]


def run(
    robots: Sequence[Robot],
    guide: Guide,
    sink: PhaseSink,
    sweep_tilts: Iterable[float],
    panel_tilt: float = 0.0,
    max_cycles: Optional[int] = None,
    on_cycle: Callable[[CycleReport], None] = lambda report: None,
    sweepers: str = "lead",
) -> int:
    """Run platoon cycles until the guide ends the path (or ``max_cycles``); returns the count.

    Cycle 0 is the start: each follower scans the panel once and the lead takes a 3D scan.
    """
    lead, followers = robots[0], list(robots[1:])
    cycle = 0
    while True:
        panel_scans = []
        if cycle > 0:
            motion = None if max_cycles is not None and cycle > max_cycles else guide.lead_motion()
            if motion is None:
                return cycle
            with _phase(sink, cycle, Phase.LEAD_MOVE, lead.name):
                lead.turn(motion.turn)
                lead.move(motion.distance)
        for index, follower in enumerate(followers, start=1):
            if cycle > 0:
                with _phase(sink, cycle, Phase.FOLLOWER_SCAN_1, follower.name):
                    panel_scans.append(follower.scan(panel_tilt))
                with _phase(sink, cycle, Phase.FOLLOWER_MOVE, follower.name):
                    step = guide.follower_motion(index)
                    follower.turn(step.turn)
                    follower.move(step.distance)
                    follower.turn(guide.face_ahead(index))
            with _phase(sink, cycle, Phase.FOLLOWER_SCAN_2, follower.name):
                panel_scans.append(follower.scan(panel_tilt))
        tilts = list(sweep_tilts)
        for follower in followers if sweepers == "all" else []:
            with _phase(sink, cycle, Phase.FOLLOWER_3D_SCAN, follower.name):
                follower.sweep(tilts)
        with _phase(sink, cycle, Phase.LEAD_3D_SCAN, lead.name):
            sweep = [lead.scan(tilt) for tilt in tilts]
        on_cycle(CycleReport(cycle, panel_scans, sweep))
        cycle += 1


class _phase:
    """Reports the start and end of a phase around the robots' work."""

    def __init__(self, sink: PhaseSink, cycle: int, phase: Phase, robot: str):
        self.args = (cycle, phase, robot)
        self.sink = sink

    def __enter__(self):
        self.sink.phase(*self.args, "start")

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.sink.phase(*self.args, "end")
