"""Fault injection into a platoon recording (issue 7), simulated or real: a copy of the bag
with sensor faults put in at chosen cycles, and a list of what was put where, so a benchmark
can score the mapper against the clean run and check what it noticed.

The faults, per cycle (cycle numbers from /platoon/phase):
- ``panel_dropout``: the follower's panel scans in that cycle see nothing ahead (the forward
  60 degrees return nothing: dust, a rock in the way, the panel turned away);
- ``false_panel``: the follower's step-1 panel scan is the one of the cycle before (a panel
  where there is none: a stale or mistaken detection);
- ``corrupt_scan``: lead sweep scans with 40 % of their ranges replaced by uniform garbage;
- ``dropped_scans``: lead sweep scans lost (every third in the sweep);
- ``stuck_servo``: the tilt readings frozen at the sweep's first angle for the whole sweep;
- ``slip_burst``: both robots' wheel odometry reports 3 times the step it made (tracks
  spinning in place);
- ``imu_spike``: the lead's IMU readings during the sweep with 20 degrees of roll added;
- ``stuck_imu``: the lead's IMU orientation frozen at its reading when the cycle starts, for
  the whole cycle (a driver that stopped updating);
- ``false_closure``: pairs of cycles (earlier, later) 15 cycles or more apart proposed to the
  mapper as loop-closure candidates (``graph.loop.candidates``); nothing in the bag changes.
  They are drawn blind: on a loop, a pair may by chance be the same place, which a benchmark
  checks against ground truth;
- ``lost_robot``: a follower that stops publishing from a cycle on (battery, a wheel stuck, the
  radio): it and the robots behind it, cut off from the platoon by it, vanish from the recording
  (their sensor topics, transforms and phases); the platoon ends at the gap.
Ground truth topics are copied untouched.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from .. import topics
from ..config import Section
from ..errors import RecordingError
from ..geometry import rotations

log = logging.getLogger(__name__)
KINDS = (
    "panel_dropout",
    "false_panel",
    "corrupt_scan",
    "dropped_scans",
    "stuck_servo",
    "slip_burst",
    "imu_spike",
    "stuck_imu",
    "false_closure",
)
CLOSURE_GAP = 15  # false closures pair cycles at least this far apart (graph.loop.min_separation)


class FaultPlan(Section):
    """Which fraction of the cycles gets each fault (drawn without overlap where possible)."""

    panel_dropout: float = 0.10
    """Fraction of the cycles whose follower panel scans see nothing ahead (dust, a rock, the panel turned away)."""
    false_panel: float = 0.0
    """Fraction whose step-1 panel scan is the cycle before's (a stale detection)."""
    corrupt_scan: float = 0.05
    """Fraction whose lead sweep scans have 40 % of their ranges replaced by garbage."""
    dropped_scans: float = 0.0
    """Fraction whose lead sweep loses every third scan."""
    stuck_servo: float = 0.0
    """Fraction whose tilt readings freeze at the sweep's first angle."""
    slip_bursts: int = 2
    """Bursts of three cycles whose wheel odometry reports 3 times the step made (tracks spinning)."""
    imu_spike: float = 0.0
    """Fraction with 20° of roll added to the lead's IMU readings during the sweep."""
    stuck_imu: float = 0.0
    """Fraction whose lead IMU orientation freezes for the cycle."""
    false_closures: int = 0
    """Cycle pairs 15 or more apart proposed to the mapper as loop-closure candidates."""
    lost_robot: Optional[str] = None
    """A follower lost at ``lost_at`` of the run, with the robots behind it (null: none)."""
    lost_at: float = 0.5
    """Where in the run the follower is lost (a fraction of the cycles)."""
    seed: int = 0
    """Random seed of the plan."""


def plan_cycles(plan: FaultPlan, cycles: int) -> dict[str, list[int]]:
    """The cycles each fault goes to; cycle 0 is left clean (the start must be seen)."""
    chosen = _planned(plan, cycles)
    if plan.lost_robot is not None:  # from that cycle on
        chosen["lost_robot"] = [min(max(1, int(round(plan.lost_at * cycles))), cycles - 1)]
    return chosen


def _planned(plan: FaultPlan, cycles: int) -> dict[str, list[int]]:
    rng = np.random.default_rng(plan.seed)
    candidates = np.arange(1, cycles)
    chosen: dict[str, list] = {}  # kind -> cycles (false closures: cycle pairs)
    for kind in KINDS:
        if kind == "slip_burst":
            starts = rng.choice(
                np.arange(1, max(2, cycles - 3)), min(plan.slip_bursts, max(0, cycles - 4)), replace=False
            )
            chosen[kind] = sorted({int(s) + k for s in starts for k in range(3)})  # bursts may overlap
            continue
        if kind == "false_closure":
            chosen[kind] = _false_closures(rng, plan.false_closures, cycles)
            continue
        n = int(round(getattr(plan, kind) * len(candidates)))
        chosen[kind] = sorted(int(c) for c in rng.choice(candidates, min(n, len(candidates)), replace=False))
    return chosen


def _false_closures(rng, count: int, cycles: int) -> list[list[int]]:
    pairs: list[list[int]] = []
    while len(pairs) < count and cycles > CLOSURE_GAP:
        later = int(rng.integers(CLOSURE_GAP, cycles))
        pair = [int(rng.integers(0, later - CLOSURE_GAP + 1)), later]
        pairs += [pair] if pair not in pairs else []
        if len(pairs) >= (cycles - CLOSURE_GAP) * (cycles - CLOSURE_GAP + 1) // 2:
            break  # every possible pair drawn
    return sorted(pairs)


def _json(msg: Any) -> dict:
    return json.loads(msg.data)


def _cycle_count(src: Path) -> int:
    from rosbags.highlevel import AnyReader

    with AnyReader([src]) as reader:
        conns = [c for c in reader.connections if c.topic == topics.PHASE]
        return 1 + max(
            (_json(reader.deserialize(raw, c.msgtype))["cycle"] for c, _, raw in reader.messages(connections=conns)),
            default=-1,
        )


def inject(src: Path | str, dst: Path | str, plan: FaultPlan, lead: str = "lead", follower: str = "follower") -> dict:
    """Write ``src`` with faults to ``dst`` (an .mcap file); returns {fault: [cycles]} (also
    written beside ``dst`` as ``dst``.faults.json)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from ..formats import atomic

    src, dst = Path(src), Path(dst)
    where = plan_cycles(plan, _cycle_count(src))
    at = {kind: set(cs) for kind, cs in where.items() if kind != "false_closure"}  # pairs: for the mapper
    store = get_typestore(Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([src], default_typestore=store)
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags' several types
        raise RecordingError(f"{src}: not a readable recording ({err})") from None
    try:
        lost = _cut_off(reader, plan.lost_robot, lead, follower)
        _copy_with_faults(reader, dst, at, lead, follower, np.random.default_rng(plan.seed + 1), lost)
    finally:
        reader.close()
    atomic.write_text(dst.with_name(dst.name + ".faults.json"), json.dumps(where, indent=1) + "\n")
    log.info("%s: faults at %s", dst, {k: len(v) for k, v in where.items()})
    return where


def _cut_off(reader, robot: Optional[str], lead: str, follower: str) -> list[str]:
    """The lost follower and the robots behind it, in the recording's platoon order."""
    if robot is None:
        return []
    from ..datasets.cycles import platoon_order

    robots = platoon_order({c.topic for c in reader.connections}, lead, follower)
    if robot not in robots[1:]:
        raise RecordingError(f"faults: lost_robot {robot} is not a follower of this platoon ({', '.join(robots)})")
    return robots[robots.index(robot) :]


def _copy_with_faults(
    reader, dst: Path, at: dict[str, set], lead: str, follower: str, rng, lost: Sequence[str] = ()
) -> None:
    from ..formats.bag_writer import BagRecorder

    faults = _Faults(at, lead, follower, rng)
    with BagRecorder(dst, epoch=0.0) as out:
        for conn, stamp, raw in reader.messages():
            msg = faults.apply(conn.topic, reader.deserialize(raw, conn.msgtype))
            if msg is not None and lost:
                msg = _without_lost(conn.topic, msg, lost, faults.cycle >= min(at["lost_robot"]))
            if msg is not None:
                out.write(conn.topic, conn.msgtype, msg, stamp * 1e-9)


def _without_lost(topic: str, msg, lost: Sequence[str], gone: bool):
    """The message as it is once ``lost`` robots stopped publishing (``gone``): theirs dropped
    (a phase they would have had too), the others' transforms without theirs. Ground truth stays."""
    if not gone or topics.is_ground_truth(topic) or topic == topics.TF_STATIC:
        return msg
    if topic == topics.PHASE:
        return None if _json(msg).get("robot") in lost else msg
    if topic == topics.TF:
        msg.transforms = [t for t in msg.transforms if t.child_frame_id.split("/")[0] not in lost]
        return msg if msg.transforms else None
    return None if topic.split("/")[1] in lost else msg


class _Faults:
    """Each message as the planned faults make it (None: dropped), in the recording's order."""

    def __init__(self, at: dict[str, set], lead: str, follower: str, rng):
        self.at, self.rng = at, rng
        self.follower_scan, self.lead_scan = topics.scan(follower), topics.scan(lead)
        self.lead_tilt, self.lead_imu = topics.tilt(lead), topics.imu(lead)
        self.odoms = (topics.odom(lead), topics.odom(follower))
        self.cycle, self.phase, self.sweep_k = -1, None, 0
        self.frozen_tilt = None
        self.frozen_imu: Optional[tuple[int, Any]] = None  # (cycle, the lead IMU's orientation when that cycle began)
        self.last_panel_scan, self.previous_cycle_panel = None, None
        self.odom_last: dict[str, tuple] = {}  # topic -> (true last, reported last) positions

    def apply(self, topic: str, msg):
        at, cycle, sweeping = self.at, self.cycle, self.phase == "lead_3d_scan"
        if topic == topics.PHASE:
            self._phase(json.loads(msg.data))
        elif topic == self.follower_scan and self.phase in ("follower_scan_1", "follower_scan_2"):
            msg = self._panel_scan(msg)
        elif topic == self.lead_scan and sweeping:
            self.sweep_k += 1
            if cycle in at["dropped_scans"] and self.sweep_k % 3 == 0:
                return None
            if cycle in at["corrupt_scan"]:
                msg.ranges = _garbage(msg, self.rng)
        elif topic == self.lead_tilt and sweeping and cycle in at["stuck_servo"]:
            self.frozen_tilt = msg.position.copy() if self.frozen_tilt is None else self.frozen_tilt
            msg.position = self.frozen_tilt
        elif topic == self.lead_imu and cycle in at["stuck_imu"]:
            msg.orientation = self._frozen_orientation(msg.orientation)
        elif topic == self.lead_imu and sweeping and cycle in at["imu_spike"]:
            _spike(msg)
        elif topic in self.odoms:
            _slip(msg, topic, self.odom_last, cycle in at["slip_burst"])
        return msg

    def _frozen_orientation(self, orientation):
        """The lead IMU's orientation when the cycle began, all through it."""
        if self.frozen_imu is None or self.frozen_imu[0] != self.cycle:
            self.frozen_imu = (self.cycle, orientation)
        return self.frozen_imu[1]

    def _phase(self, event: dict) -> None:
        if event["event"] != "start":
            self.phase = None
            return
        if event["cycle"] != self.cycle:
            self.previous_cycle_panel, self.cycle = self.last_panel_scan, event["cycle"]
        self.phase, self.sweep_k, self.frozen_tilt = event["phase"], 0, None

    def _panel_scan(self, msg):
        if self.phase == "follower_scan_1":
            self.last_panel_scan = msg
        at, cycle = self.at, self.cycle
        if cycle in at["false_panel"] and self.phase == "follower_scan_1" and self.previous_cycle_panel is not None:
            return _restamped(self.previous_cycle_panel, msg.header.stamp)
        if cycle in at["panel_dropout"]:
            msg.ranges = _blind_ahead(msg)
        return msg


def _spike(msg) -> None:
    """The IMU's attitude turned 20 degrees about x."""
    o = msg.orientation
    q = rotations.to_quaternion(rotations.from_quaternion([o.x, o.y, o.z, o.w]) @ rotations.rot_x(math.radians(20)))
    o.x, o.y, o.z, o.w = (float(v) for v in q)


def _restamped(msg, stamp):
    msg.header.stamp = stamp
    return msg


def _blind_ahead(msg) -> np.ndarray:
    angles = msg.angle_min + msg.angle_increment * np.arange(len(msg.ranges))
    ranges = np.array(msg.ranges, np.float32)
    ranges[np.abs(angles) < math.radians(30)] = np.nan
    return ranges


def _garbage(msg, rng) -> np.ndarray:
    ranges = np.array(msg.ranges, np.float32)
    hit = rng.random(len(ranges)) < 0.4
    ranges[hit] = rng.uniform(msg.range_min, msg.range_max, hit.sum()).astype(np.float32)
    return ranges


def _slip(msg, topic: str, last: dict, slipping: bool) -> None:
    """Wheel odometry that reports three times its true step while ``slipping`` (the error
    accumulates: after a burst the reported pose stays off, as a real one would)."""
    p = msg.pose.pose.position
    true = np.array([p.x, p.y])
    true_last, reported_last = last.get(topic, (true, true))
    reported = reported_last + (3.0 if slipping else 1.0) * (true - true_last)
    last[topic] = (true, reported)
    p.x, p.y = float(reported[0]), float(reported[1])
