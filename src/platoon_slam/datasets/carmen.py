"""CARMEN logs (`.log`, `.clf`, plain or gzip, recognised by content): 2D laser scans with the
robot's wheel odometry, as the classic SLAM benchmark logs (Radish, Freiburg) are distributed.

Lines read (the rest, PARAM, NEFF, SYNC..., are counted and skipped):
- ``ODOM x y theta tv rv accel ts host logger_ts``: wheel odometry;
- ``FLASER n r1..rn x y theta odom_x odom_y odom_theta ts host logger_ts``: a front laser scan
  over 180 degrees with the robot's pose (in the "corrected" logs, a reference SLAM solution);
- ``ROBOTLASER1 type start fov resolution max_range accuracy remission_mode n r1..rn m
  e1..em laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fwd side turn ts host
  logger_ts``;
- ``RAWLASER1..4 type start fov resolution max_range accuracy remission_mode n r1..rn m
  e1..em ts host logger_ts`` (no pose).

A scan's odometry is the latest ODOM line before it in the file (by line, not by time: some
logs' stamps have six significant digits only) where the log has ODOM lines; in a log without
them, the odometry its own line carries (FLASER's ``odom_x odom_y odom_theta``, ROBOTLASER1's
robot pose), at the scan's own time. Where a log has both, the ODOM lines win: in the
"corrected" benchmark logs the laser lines' odometry fields were overwritten with the
reference solution.

Those logs re-anchor their ODOM lines too: each laser line is followed by an ODOM line that
repeats its (reference) pose, and the wheel odometry goes on from there. The jump to such a
line is the correction, not a motion, so the ODOM lines are chained without it (RawOdometry):
what is left is the wheel odometry alone. Taken as written, a scan's odometry would be the
reference pose of the scan before plus one interval's wheel motion, the reference leaking into
every step.
"""

from __future__ import annotations

import gzip
import logging
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .. import stamps as timestamps
from ..geometry import se2
from ..errors import RecordingError

log = logging.getLogger(__name__)
TAGS = ("FLASER", "ROBOTLASER1", "RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4", "ODOM")
MAX_RANGE_M = 81.0  # a reading this long is a SICK's "no return"; logs in mm are refused below


@dataclass
class CarmenScan:
    line: int
    stamp: float
    ranges: np.ndarray  # m
    angles: np.ndarray  # rad, counter-clockwise from the robot's x axis
    max_range: float
    odometry: Optional[np.ndarray]  # [x, y, theta]: the latest ODOM line's, or the line's own (see above)
    pose: Optional[np.ndarray]  # [x, y, theta] the log gives with the scan (corrected logs: reference)
    stamp_ns: int = 0  # ``stamp`` exactly as the log writes it (stamps.py)
    line_odometry: Optional[np.ndarray] = None  # the odometry the laser line itself carries

    def points(self, min_range: float = 0.05) -> np.ndarray:
        ok = np.isfinite(self.ranges) & (self.ranges > min_range) & (self.ranges < self.max_range - 0.01)
        r, a = self.ranges[ok], self.angles[ok]
        return np.column_stack([r * np.cos(a), r * np.sin(a)])


@dataclass
class CarmenLog:
    path: Path
    scans: list[CarmenScan]
    odometry_lines: int
    skipped: dict[str, int] = field(default_factory=dict)  # tag -> lines not used

    @property
    def odometry_source(self) -> str:
        """Where the scans' odometry came from: "ODOM lines", "laser lines" or "none"."""
        if self.odometry_lines:
            return "ODOM lines"
        return "laser lines" if any(s.line_odometry is not None for s in self.scans) else "none"


class RawOdometry:
    """The ODOM lines chained without the jumps to re-anchoring lines: an ODOM line that jumps
    to the pose of the laser line just before it (see the module's notes). One that repeats
    the line before it is no jump (a robot standing still, whose laser line says where)."""

    def __init__(self):
        self.pose: Optional[np.ndarray] = None  # [x, y, theta]
        self.reanchored = 0
        self._line: Optional[np.ndarray] = None  # the last ODOM line as written
        self._offset: Optional[np.ndarray] = None  # (3, 3): chained pose from the line's own
        self._fresh = False  # a wheel reading since the last re-anchoring

    def add(self, odom: np.ndarray, laser_pose: Optional[np.ndarray]) -> None:
        """An ODOM line; ``laser_pose``: the pose field of the laser line just before it, if any."""
        jumped = self._line is not None and not np.array_equal(odom, self._line)
        self._line = odom
        if jumped and self.pose is not None and laser_pose is not None and np.array_equal(odom, laser_pose):
            self._offset = se2.from_xytheta(*self.pose) @ se2.inverse(se2.from_xytheta(*odom))
            self.reanchored += 1
            self._fresh = False
            return
        self.pose = odom if self._offset is None else se2.to_xytheta(self._offset @ se2.from_xytheta(*odom))
        self._fresh = True

    def at_scan(self) -> Optional[np.ndarray]:
        """The odometry at a laser line; None where none was read, or where nothing but the
        re-anchoring line came since the scan before (orebro's: the wheels' motion is not in
        the log, and standing still would be a false reading)."""
        return self.pose.copy() if self.pose is not None and self._fresh else None


def is_carmen(path: Path | str) -> bool:
    """Whether the file's first lines look like a CARMEN log (gzip or plain)."""
    try:
        with _open(Path(path)) as f:
            for _ in range(200):
                line = f.readline()
                if not line:
                    return False
                tag = line.split(maxsplit=1)[0] if line.strip() else ""
                if tag in TAGS or tag == "PARAM":
                    return True
                if tag and not tag.startswith("#"):
                    return False
    except (OSError, UnicodeDecodeError, EOFError, gzip.BadGzipFile):
        return False
    return False


def _open(path: Path):
    with open(path, "rb") as raw:
        magic = raw.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="ascii", errors="strict")
    return open(path, encoding="ascii", errors="strict")


def _floats(fields: list[str], path: Path, number: int, tag: str) -> list[float]:
    try:
        values = [float(v) for v in fields]
    except ValueError:
        raise RecordingError(f"{path}:{number}: a field of {tag} is not a number") from None
    if not all(map(math.isfinite, values)):
        raise RecordingError(f"{path}:{number}: {tag} has a value that is not finite")
    return values


def _laser(tag: str, f: list[str], path: Path, number: int):
    """(ranges, angles, max_range, pose, the line's odometry, stamp's text) of one laser line."""
    if tag == "FLASER":
        n = _count(f, 1, path, number, tag)
        _need(f, 2 + n + 9, path, number, tag)
        values = _floats(f[2 : 2 + n + 7], path, number, tag)
        ranges = np.array(values[:n])
        # CARMEN's carmen_laser_get_fov: 181 or 361 beams span 180 degrees end to end; 180 or
        # 360 span one step less, centred.
        angles = -math.pi / 2 + (
            np.arange(n) * (math.pi / max(n - 1, 1)) if n % 2 else (np.arange(n) + 0.5) * (math.pi / n)
        )
        return ranges, angles, MAX_RANGE_M, np.array(values[n : n + 3]), np.array(values[n + 3 : n + 6]), f[2 + n + 6]
    n = _count(f, 8, path, number, tag)
    head = _floats(f[2:8], path, number, tag)
    start, fov, _, max_range = head[0], head[1], head[2], head[3]
    _need(f, 9 + n + 1, path, number, tag)
    ranges = np.array(_floats(f[9 : 9 + n], path, number, tag))
    m = _count(f, 9 + n, path, number, tag)
    rest = 10 + n + m
    angles = start + np.arange(n) * (fov / max(n - 1, 1))
    if tag == "ROBOTLASER1":
        _need(f, rest + 12, path, number, tag)
        values = _floats(f[rest : rest + 12], path, number, tag)
        robot = np.array(values[3:6])  # the robot's odometry pose at the scan's time
        return ranges, angles, max_range or MAX_RANGE_M, robot, robot.copy(), f[rest + 11]
    _need(f, rest + 1, path, number, tag)
    _floats(f[rest : rest + 1], path, number, tag)
    return ranges, angles, max_range or MAX_RANGE_M, None, None, f[rest]


def _count(f: list[str], at: int, path: Path, number: int, tag: str) -> int:
    try:
        n = int(f[at])
    except (IndexError, ValueError):
        raise RecordingError(f"{path}:{number}: {tag} needs a reading count at field {at}") from None
    if n < 0 or n > 100_000:
        raise RecordingError(f"{path}:{number}: {tag} reading count {n} is not plausible")
    return n


def _need(f: list[str], count: int, path: Path, number: int, tag: str) -> None:
    if len(f) < count:
        raise RecordingError(f"{path}:{number}: {tag} is cut short ({len(f)} fields, at least {count} expected)")


def read(path: Path | str) -> CarmenLog:
    path = Path(path)
    try:
        with _open(path) as f:
            scans, odom_lines, skipped = _read_lines(f, path)
    except OSError as err:
        raise RecordingError(f"{path}: cannot read CARMEN log ({err.strerror or err})") from None
    except (UnicodeDecodeError, EOFError, gzip.BadGzipFile, zlib.error) as err:
        raise RecordingError(
            f"{path}: not a CARMEN text log, or a truncated or damaged gzip ({type(err).__name__})"
        ) from None
    if not scans:
        raise RecordingError(f"{path}: no laser lines ({', '.join(TAGS[:-1])})")
    finite = np.concatenate([s.ranges for s in scans])
    if np.median(finite) > 200:  # no laser in these logs sees that far: millimetres, not metres
        raise RecordingError(
            f"{path}: the median range is {np.median(finite):.0f}; CARMEN logs are in metres "
            "(this looks like millimetres)"
        )
    longest = float(finite.max())
    for scan in scans:  # the log's longest reading is its laser's "no return" (50, 81.91, 32.77 m...)
        scan.max_range = min(scan.max_range, longest)
        if not odom_lines:
            scan.odometry = scan.line_odometry
    if skipped:
        log.info("%s: lines skipped: %s", path, skipped)
    result = CarmenLog(path, scans, odom_lines, skipped)
    log.info("%s: odometry from the %s", path, result.odometry_source)
    return result


def _read_lines(lines, path: Path) -> tuple[list[CarmenScan], int, dict[str, int]]:
    """The log's laser scans (each with the odometry last read before it), how many ODOM lines
    it has, and the other lines skipped, by tag."""
    scans: list[CarmenScan] = []
    skipped: dict[str, int] = {}
    odometry, odom_lines, laser_pose = RawOdometry(), 0, None
    for number, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        tag = fields[0]
        if tag == "ODOM":
            _need(fields, 4, path, number, tag)
            odometry.add(np.array(_floats(fields[1:4], path, number, tag)), laser_pose)
            odom_lines += 1
            laser_pose = None
        elif tag in TAGS:
            ranges, angles, max_range, pose, own, stamp = _laser(tag, fields, path, number)
            laser_pose = pose
            odom = odometry.at_scan()
            scans.append(
                CarmenScan(
                    number, float(stamp), ranges, angles, max_range, odom, pose, timestamps.from_text(stamp), own
                )
            )
        else:
            skipped[tag] = skipped.get(tag, 0) + 1
    if odometry.reanchored:
        log.info(
            "%s: %d ODOM lines re-anchor the odometry to a laser line's pose: their jumps left out",
            path,
            odometry.reanchored,
        )
    return scans, odom_lines, skipped
