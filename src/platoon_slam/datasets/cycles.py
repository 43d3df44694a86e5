"""Platoon cycles from a recording: the scans, IMU and odometry of each 3-step cycle.

The cycle boundaries come from `/platoon/phase` (docs/recording.md): step-1 and step-2 panel
scans of the follower, the lead's sweep, the lead's IMU during the sweep (it is stationary)
and both robots' wheel odometry when the sweep starts. A longer platoon's followers behind the
first (``behind``) each measure the robot ahead of them the same way. Only sensor topics are read.
"""

from __future__ import annotations

import json
import logging
import re
import logging.handlers
import os
import pickle
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from queue import Full, Queue
from typing import Collection, Iterator, Optional, Sequence, cast

import numpy as np

from .. import topics
from ..errors import RecordingError
from ..geometry import rotations, se3
from ..types import LaserScan
from .gyro import GyroIntegrator, GyroTurn
from .rosbag import Recording, scan_from_msg, stamp_seconds

log = logging.getLogger(__name__)
TILT_MATCH = 0.01  # a tilt reading belongs to the scan stamped within this many seconds
MAX_AGE = 1.0  # odometry or IMU older than this (s) when a sweep starts counts as missing
STUCK_READINGS = 5  # this many readings in a sweep that do not change (IMU, tilt): stuck
# rad: a sweep whose tilt readings span less than this is not a sweep (the servo's reading is
# stuck: the scans' angles are unknown); a sweep spans tens of degrees in steps of a few
STUCK_TILT_SPAN = np.radians(0.5)
# rad: the lead stands still through its sweep, so the IMU's attitude over the sweep must match
# the one when it starts (noise: a tenth of a degree); beyond this it jumped (a spike)
ATTITUDE_JUMP = np.radians(3.0)
MAX_ROBOTS = 8  # the longest platoon read (the simulator records 2-8)


@dataclass
class FollowerReadings:
    """A follower behind the first one in a longer platoon: its panel scans of the robot ahead
    and its attitude while the lead swept (it stands still)."""

    panel_scan_1: Optional[LaserScan] = None  # after the robot ahead moved
    panel_scan_2: Optional[LaserScan] = None  # after this one moved
    roll_pitch: Optional[tuple[float, float]] = None
    imu_samples: int = 0


@dataclass
class Cycle:
    index: int
    panel_scan_1: Optional[LaserScan] = None  # step 1: after the lead moved
    panel_scan_2: Optional[LaserScan] = None  # step 2: after the follower moved
    sweep: list[LaserScan] = field(default_factory=list)
    lead_roll_pitch: Optional[tuple[float, float]] = None  # median over the sweep
    follower_roll_pitch: Optional[tuple[float, float]] = None  # median over the lead's sweep (it stands still)
    imu_samples: dict[str, int] = field(default_factory=dict)  # IMU readings behind each median
    odometry: dict[str, np.ndarray] = field(default_factory=dict)  # [x, y, theta] per robot
    odometry_frames: dict[str, tuple[str, str]] = field(default_factory=dict)  # its (frame_id, child_frame_id)
    odometry_poses: dict[str, np.ndarray] = field(default_factory=dict)  # its whole pose (4, 4), for map -> odom
    imu_yaw: dict[str, float] = field(default_factory=dict)  # each robot's IMU yaw (drifts)
    imu_roll_pitch: dict[str, tuple[float, float]] = field(default_factory=dict)  # when the sweep starts
    stamp: float = 0.0  # start of the lead's sweep (s)
    stamp_ns: int = 0  # ... exactly (stamps.py)
    # Sweep scans left out or lost, by reason ("no tilt reading", "out of order", "servo stuck",
    # "missing from the sweep"); summary.json counts them.
    skipped_scans: dict[str, int] = field(default_factory=dict)
    imu_stuck: list[str] = field(default_factory=list)  # robots whose IMU was stuck (left out)
    imu_jumped: list[str] = field(default_factory=list)  # robots whose attitude jumped in the sweep (left out)
    gyro_turns: dict[str, GyroTurn] = field(default_factory=dict)  # each robot's gyro over its move (gyro.py)
    behind: dict[str, FollowerReadings] = field(default_factory=dict)  # the followers behind the first, in order
    follower_sweeps: dict[str, list[LaserScan]] = field(default_factory=dict)  # where the followers sweep too
    # The followers the cycle's phases name (a lost one has none); None where phases name no robot.
    followers_seen: Optional[set[str]] = None

    def missing(self, robot: str) -> bool:
        """Whether the follower took no part in the cycle (it was lost), as far as the phases tell."""
        return self.followers_seen is not None and robot not in self.followers_seen

    def skip(self, reason: str) -> None:
        self.skipped_scans[reason] = self.skipped_scans.get(reason, 0) + 1


def _odom_pose(msg) -> np.ndarray:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return se3.from_rt(rotations.from_quaternion([q.x, q.y, q.z, q.w]), np.array([p.x, p.y, p.z]))


def _odom_xytheta(msg) -> np.ndarray:
    q = msg.pose.pose.orientation
    yaw = rotations.to_rpy(rotations.from_quaternion([q.x, q.y, q.z, q.w]))[2]
    return np.array([msg.pose.pose.position.x, msg.pose.pose.position.y, yaw])


def _stuck(samples: dict[str, list]) -> list[str]:
    """The robots whose IMU gave one reading, bit for bit, all through the sweep: a working
    one's noise never repeats (a driver that stopped updating, a frozen filter)."""
    return [name for name, q in samples.items() if len(q) >= STUCK_READINGS and not np.ptp(np.array(q), axis=0).any()]


def _median_roll_pitch(quaternions: list) -> tuple[float, float]:
    roll, pitch = np.median(rotations.rpy_of_quaternions(np.array(quaternions))[:, :2], axis=0)
    return float(roll), float(pitch)


def _check_attitude(cycle: Cycle, robot: str) -> None:
    """The lead's attitude over its sweep against the one when the sweep started: standing
    still, they agree. If not, which is right is unknown, so no attitude measurement is kept
    for the cycle (the mapper levels the sweep with the reading at its start)."""
    start = cycle.imu_roll_pitch.get(robot)
    now = cycle.lead_roll_pitch
    jump = 0.0 if start is None or now is None else max(abs(a - b) for a, b in zip(now, start))
    if jump <= ATTITUDE_JUMP:
        return
    log.warning(
        "cycle %d: %s's IMU attitude moved %.1f deg during the sweep while it stood still (a spike); its "
        "attitude is left out of this cycle",
        cycle.index,
        robot,
        np.degrees(jump),
    )
    cycle.imu_jumped.append(robot)
    cycle.lead_roll_pitch = None


def _check_servo(cycle: Cycle) -> None:
    """A sweep whose tilt readings do not move has scans at unknown angles: left out whole
    (the platoon's panels and IMU still place the lead)."""
    tilts = [s.tilt for s in cycle.sweep]
    if len(tilts) < STUCK_READINGS or np.ptp(tilts) >= STUCK_TILT_SPAN:
        return
    log.warning(
        "cycle %d: the lead's tilt readings spanned %.2f deg over its %d sweep scans (servo stuck); the "
        "sweep is left out",
        cycle.index,
        np.degrees(np.ptp(tilts)),
        len(tilts),
    )
    for _ in tilts:
        cycle.skip("servo stuck")
    cycle.sweep = []


def _check_gaps(cycle: Cycle) -> None:
    """Scans lost from a sweep (a dropped message) leave gaps in its tilt steps, which are
    otherwise even: the missing scans not left out here already are counted; the sweep is used
    with the rest."""
    steps = np.diff(np.sort([s.tilt for s in cycle.sweep]))
    if len(steps) < STUCK_READINGS:
        return
    typical = np.percentile(steps, 25)  # still the servo's step with a third of the scans lost
    gaps = steps[steps > 1.5 * typical]
    missing = int(np.round(gaps / typical).sum() - len(gaps)) if typical > 0 else 0
    missing -= sum(cycle.skipped_scans.values())  # the reader's own leaving out made gaps too
    if missing > 0:
        log.warning(
            "cycle %d: %d scans missing from the lead's sweep (tilt gaps up to %.1f deg where it steps %.1f "
            "deg); mapped with the rest",
            cycle.index,
            missing,
            np.degrees(gaps.max()),
            np.degrees(typical),
        )
        for _ in range(missing):
            cycle.skip("missing from the sweep")


def platoon_order(available: Collection[str], lead: str = "lead", follower: str = "follower") -> list[str]:
    """The robots of a recording, lead first, each follower measuring the one ahead: the
    configured follower and, behind it, those whose names count on from its number
    (follower1, follower2, ...; docs/recording.md). Where the configured follower has no scan
    topic but ``<follower>1`` has, the platoon is the simulator's longer one, numbered from 1."""
    first = follower
    if topics.scan(follower) not in available and topics.scan(f"{follower}1") in available:
        first = f"{follower}1"
    robots = [lead, first]
    numbered = re.fullmatch(r"(.*?)(\d+)", first)
    while numbered is not None and len(robots) < MAX_ROBOTS:
        following = f"{numbered[1]}{int(numbered[2]) + len(robots) - 1}"
        if topics.scan(following) not in available:
            break
        robots.append(following)
    return robots


def read_cycles(
    rec: Recording, lead: str = "lead", follower: str = "follower", behind: Sequence[str] = ()
) -> Iterator[Cycle]:
    """Cycles in order, each yielded when its lead sweep ends; ``behind``: the followers
    behind ``follower``, in order (platoon_order)."""
    available = rec.topics()
    needed = [topics.PHASE, topics.scan(lead), topics.scan(follower), topics.tilt(lead), topics.imu(lead)]
    needed += [topics.scan(name) for name in behind]
    for name in needed:
        if name not in available:
            raise RecordingError(
                f"{rec.path}: topic {name} is missing; mapping needs {', '.join(needed)} (a recording "
                "that names them otherwise needs a topic map: `topics:` in the mapping configuration)"
            )
    reader = _CycleReader(rec, [lead, follower, *behind], available)
    optional = [t for name in (follower, *behind) for t in (topics.tilt(name), topics.imu(name)) if t in available]
    for topic, t, lazy in rec.messages(needed + reader.odom_topics + optional, lazy=True):
        if topic in reader.state_topics:
            reader.state(topic, t, lazy)
            continue
        done = reader.message(topic, t, lazy.get())
        if done is not None:
            yield done


class _CycleReader:
    """read_cycles' state between messages: the cycle being read, its phase, and the latest
    tilt, odometry and IMU readings."""

    def __init__(self, rec: Recording, robots: list[str], available: Collection[str]):
        self.path, self.robots = rec.path, robots
        self.lead, self.follower, self.behind = robots[0], robots[1], robots[2:]
        self.odom_topics = [topics.odom(name) for name in robots if topics.odom(name) in available]
        self.imu_topics = [topics.imu(name) for name in robots if topics.imu(name) in available]
        self.state_topics = set(self.odom_topics) | set(self.imu_topics)
        self.tilt_topics = {topics.tilt(name) for name in robots}
        self.lead_scan = topics.scan(self.lead)
        self.follower_scans = {topics.scan(name): name for name in robots[1:]}
        self.cycle: Optional[Cycle] = None
        self.phase = None
        self.phase_robot: Optional[str] = None  # the robot the phase names, where it names one
        self.tilt = {name: (-np.inf, 0.0) for name in robots}  # (stamp, angle) last reported
        self.odom: dict = {}  # robot -> the latest odometry message, decoded only when a sweep starts
        self.imu: dict = {}  # robot -> the latest IMU message, likewise
        self.rp: dict[str, list] = {name: [] for name in robots}  # IMU roll/pitch during the lead's sweep
        self.gyros = {name: GyroIntegrator() for name in robots}
        self.moving: Optional[str] = None  # the robot whose move phase this is

    def state(self, topic: str, t: float, lazy) -> None:
        """An odometry or IMU message: kept, undecoded; during the sweep the IMU's attitude too."""
        robot = topic.split("/")[1]
        (self.odom if topic in self.odom_topics else self.imu)[robot] = (t, lazy)
        if topic not in self.imu_topics:
            return
        self.gyros[robot].add(t, lazy.imu_angular_velocity(), moving=robot == self.moving)
        if self.phase == "lead_3d_scan" and self.cycle is not None:
            self.rp[robot].append(lazy.imu_orientation())  # both robots stand still: average the noise

    def message(self, topic: str, t: float, msg) -> Optional[Cycle]:
        """Any other message; the cycle, once its sweep has ended."""
        if topic == topics.PHASE:
            return self._phase(t, json.loads(msg.data))
        if topic in self.tilt_topics:
            self.tilt[topic.split("/")[1]] = (stamp_seconds(msg.header), float(msg.position[0]))
        elif self.cycle is None:
            return None
        elif topic == self.lead_scan and self.phase == "lead_3d_scan":
            self._sweep_scan(self.cycle, msg)
        elif topic in self.follower_scans and self.phase in ("follower_scan_1", "follower_scan_2"):
            self._panel_scan(self.cycle, self.follower_scans[topic], msg)
        elif topic in self.follower_scans and self.phase == "follower_3d_scan":
            self._follower_sweep_scan(self.cycle, self.follower_scans[topic], msg)
        return None

    def _follower_sweep_scan(self, cycle: Cycle, robot: str, msg) -> None:
        """A follower's sweep scan, in its own sweep phase, at the tilt it reported with it."""
        if self.phase_robot is not None and self.phase_robot != robot:
            return
        sweep = cycle.follower_sweeps.setdefault(robot, [])
        scan = self._swept(cycle, robot, msg, sweep)
        if scan is not None:
            sweep.append(scan)

    def _panel_scan(self, cycle: Cycle, robot: str, msg) -> None:
        """A follower's scan in a panel phase: its own phase's, where the phase names its robot
        (in a longer platoon the others' lasers may run on meanwhile)."""
        if self.phase_robot is not None and self.phase_robot != robot:
            return
        scan = scan_from_msg(msg, self.tilt[robot][1])
        first = self.phase == "follower_scan_1"
        if robot == self.follower:
            if first:
                cycle.panel_scan_1 = scan
            else:
                cycle.panel_scan_2 = scan
            return
        readings = cycle.behind.setdefault(robot, FollowerReadings())
        if first:
            readings.panel_scan_1 = scan
        else:
            readings.panel_scan_2 = scan

    def _phase(self, t: float, event: dict) -> Optional[Cycle]:
        cycle = self.cycle
        if cycle is not None and event["cycle"] < cycle.index:
            raise RecordingError(
                f"{self.path}: {topics.PHASE} at {t:.6f} s announces cycle {event['cycle']} after "
                f"cycle {cycle.index}; expected cycle numbers that never go back"
            )
        if event["event"] == "start":
            if cycle is None or event["cycle"] != cycle.index:
                cycle = self.cycle = Cycle(event["cycle"])
            if "robot" in event:
                seen = cycle.followers_seen = cycle.followers_seen or set()
                seen.update({event["robot"]} - {self.lead})
            phase = self.phase = event["phase"]
            self.phase_robot = event.get("robot") if self.behind or self.phase == "follower_3d_scan" else None
            if phase.endswith("_move"):
                self.moving = event.get("robot")
            if phase == "lead_3d_scan":
                self._sweep_starts(cycle, t)
            return None
        self.phase = self.moving = self.phase_robot = None
        if event["phase"] == "lead_3d_scan" and cycle is not None:
            self._sweep_ends(cycle)
            return cycle
        return None

    def _sweep_starts(self, cycle: Cycle, t: float) -> None:
        """The robots' state when the sweep starts, where it is fresh."""
        fresh_odom = {name: m.get() for name, (tm, m) in self.odom.items() if t - tm < MAX_AGE}
        cycle.odometry = {name: _odom_xytheta(m) for name, m in fresh_odom.items()}
        cycle.odometry_frames = {name: (m.header.frame_id, m.child_frame_id) for name, m in fresh_odom.items()}
        cycle.odometry_poses = {name: _odom_pose(m) for name, m in fresh_odom.items()}
        fresh = {
            name: rotations.rpy_of_quaternions(m.imu_orientation())[0]
            for name, (tm, m) in self.imu.items()
            if t - tm < MAX_AGE
        }
        cycle.imu_yaw = {name: float(rpy[2]) for name, rpy in fresh.items()}
        cycle.imu_roll_pitch = {name: (float(rpy[0]), float(rpy[1])) for name, rpy in fresh.items()}
        self.rp = {name: [] for name in self.robots}

    def _sweep_ends(self, cycle: Cycle) -> None:
        """The sweep's attitude (medians), its IMU, servo and gaps checked."""
        rp, lead, follower = self.rp, self.lead, self.follower
        for name in _stuck(rp):
            log.warning(
                "cycle %d: %s's IMU repeated one reading through the sweep (stuck); its attitude "
                "and yaw are left out of this cycle",
                cycle.index,
                name,
            )
            cycle.imu_stuck.append(name)
            rp[name] = []
            cycle.imu_yaw.pop(name, None)
            cycle.imu_roll_pitch.pop(name, None)
        cycle.imu_samples = {name: len(r) for name, r in rp.items() if r}
        turns = {name: gyro.turn() for name, gyro in self.gyros.items()}
        # a stuck IMU's rates are suspect too
        cycle.gyro_turns = {n: turn for n, turn in turns.items() if turn is not None and n not in cycle.imu_stuck}
        if rp[lead]:
            cycle.lead_roll_pitch = _median_roll_pitch(rp[lead])
            _check_attitude(cycle, lead)
        _check_servo(cycle)
        _check_gaps(cycle)
        cycle.follower_roll_pitch = self._standing_attitude(cycle, follower)
        for name in self.behind:
            readings = cycle.behind.setdefault(name, FollowerReadings())
            readings.roll_pitch = self._standing_attitude(cycle, name)
            readings.imu_samples = cycle.imu_samples.get(name, 0)

    def _standing_attitude(self, cycle: Cycle, robot: str) -> Optional[tuple[float, float]]:
        """A follower's attitude while the lead swept (the median of its readings), else its
        reading when the sweep started."""
        if self.rp[robot]:
            return _median_roll_pitch(self.rp[robot])
        if robot in cycle.imu_roll_pitch:
            cycle.imu_samples[robot] = 1
            return cycle.imu_roll_pitch[robot]
        return None

    def _sweep_scan(self, cycle: Cycle, msg) -> None:
        """A lead scan of the sweep, at the tilt last reported (left out without one, or out of order)."""
        scan = self._swept(cycle, self.lead, msg, cycle.sweep)
        if scan is None:
            return
        if not cycle.sweep:
            cycle.stamp, cycle.stamp_ns = scan.stamp, scan.stamp_ns or 0
        cycle.sweep.append(scan)

    def _swept(self, cycle: Cycle, robot: str, msg, sweep: list) -> Optional[LaserScan]:
        """A sweep scan of ``robot`` at the tilt it last reported, or None (logged; a lead scan
        counted by reason) where it is not after the ``sweep``'s last or has no tilt reading of
        its own: without its own servo angle it would be placed at the wrong tilt."""
        tilt_stamp, angle = self.tilt[robot]
        scan = scan_from_msg(msg, angle)
        if sweep and scan.stamp <= sweep[-1].stamp:
            log.warning(
                "cycle %d: %s stamped %.6f s, not after the previous scan's %.6f s; left out",
                cycle.index,
                topics.scan(robot),
                scan.stamp,
                sweep[-1].stamp,
            )
            reason = "out of order"
        elif abs(tilt_stamp - scan.stamp) > TILT_MATCH:
            log.warning("cycle %d: %s scan at %.3f has no tilt reading; left out", cycle.index, robot, scan.stamp)
            reason = "no tilt reading"
        else:
            return scan
        if robot == self.lead:
            cycle.skip(reason)
        return None


def prefetched(items: Iterator, depth: int = 2) -> Iterator:
    """``items`` produced in a background thread, up to ``depth`` ahead: reading a recording
    is Python-bound, while mapping a cycle spends most of its time in NumPy and SciPy, which
    release the interpreter lock, so the two overlap on a second core. An error in the reader
    is raised here, in order, after the items before it."""
    producer = _Producer(items, depth)
    producer.thread.start()
    try:
        while True:
            item, err = producer.queue.get()
            if item is _Producer.DONE:
                if err is not None:
                    raise err
                return
            yield item
    finally:
        producer.stop.set()
        producer.thread.join()


class _Producer:
    """prefetched's background thread: each item, then DONE with the error that ended it (or None)."""

    DONE = object()

    def __init__(self, items: Iterator, depth: int):
        self.items = items
        self.queue: Queue = Queue(maxsize=depth)
        self.stop = threading.Event()  # the consumer has gone: the producer ends too
        self.thread = threading.Thread(target=self._produce, daemon=True, name="read-cycles")

    def _put(self, entry) -> bool:
        while not self.stop.is_set():
            try:
                self.queue.put(entry, timeout=0.1)
                return True
            except Full:
                continue
        return False

    def _produce(self) -> None:
        try:
            for item in self.items:
                if not self._put((item, None)):
                    return
            self._put((self.DONE, None))
        except BaseException as err:  # handed to the consumer, raised there
            self._put((self.DONE, err))


def read_ahead(
    path,
    lead: str = "lead",
    follower: str = "follower",
    depth: int = 4,
    topics: Optional[dict[str, str]] = None,
    behind: Sequence[str] = (),
) -> Iterator[Cycle]:
    """read_cycles of the recording at ``path`` in a child process, up to ``depth`` cycles
    ahead. Reading is pure Python and holds the interpreter lock, so in a thread (prefetched)
    it takes turns with the mapper's own Python; a process has its own lock and core.

    The child is a fresh interpreter, not a fork (forking a process that runs threads can
    deadlock the child). It pickles its cycles, log records and errors down a pipe that only
    it writes to, so its end, however it comes, is an end of file here and never a wait on
    a half-sent cycle. Errors are raised here, in order, as in prefetched; the child's log
    records go to this process's handlers."""
    package_root = str(Path(__file__).resolve().parents[2])  # the child runs this very code
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [package_root, os.environ.get("PYTHONPATH")])))
    level = logging.getLogger("platoon_slam").getEffectiveLevel()
    args = [str(path), lead, follower, str(depth), str(level), json.dumps(topics or {}), json.dumps(list(behind))]
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, *args], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, env=env
    )
    stdout = child.stdout
    assert stdout is not None  # a pipe, as asked
    try:
        while True:
            try:
                kind, item = pickle.load(stdout)
            except (EOFError, pickle.UnpicklingError):
                # Killed (say by the out-of-memory killer) or crashed before sending its error.
                raise RecordingError(
                    f"{path}: the process reading it ended without finishing (exit code {child.wait()})"
                ) from None
            if kind == "log":
                logging.getLogger(item.name).handle(item)
            elif kind == "error":
                raise item
            elif kind == "end":
                return
            else:
                yield item
    finally:
        stdout.close()
        if child.poll() is None:
            child.terminate()
        child.wait()


_CHILD = "import sys; from platoon_slam.datasets.cycles import _serve_cycles; _serve_cycles(*sys.argv[1:])"


def _serve_cycles(
    path: str, lead: str, follower: str, depth: str, level: str, topics: str = "{}", behind: str = "[]"
) -> None:
    """The child's side of read_ahead: cycles, log records and the error, pickled to stdout."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it ends us
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # a stray print goes to stderr, never into the stream
    outbox: Queue = Queue(maxsize=int(depth))
    root = logging.getLogger()
    root.setLevel(int(level))
    root.addHandler(_ForwardLogs(outbox))
    sender = threading.Thread(target=_send_all, args=(outbox, out), daemon=True)
    sender.start()
    try:
        with Recording(path, json.loads(topics)) as rec:
            for cycle in read_cycles(rec, lead, follower, json.loads(behind)):
                outbox.put(("cycle", cycle))
        outbox.put(("end", None))
    except BaseException as err:  # handed to the parent, raised there
        outbox.put(("error", err))
    sender.join()


class _ForwardLogs(logging.handlers.QueueHandler):
    def enqueue(self, record: logging.LogRecord) -> None:
        cast(Queue, self.queue).put(("log", record))


def _send_all(outbox: Queue, out) -> None:
    while True:
        kind, item = outbox.get()
        try:
            data = pickle.dumps((kind, item), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # an error that cannot be pickled still reaches the parent, as text
            kind, item = "error", RecordingError(f"{type(item).__name__}: {item}")
            data = pickle.dumps((kind, item), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            out.write(data)
            out.flush()
        except BrokenPipeError:  # the consumer has gone
            os._exit(0)
        if kind in ("end", "error"):
            return
