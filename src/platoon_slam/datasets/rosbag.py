"""Reading ROS 1 and ROS 2 bags (MCAP or SQLite) with rosbags' AnyReader.

Ground truth is fenced off: ``messages()`` refuses ``/ground_truth/`` topics and never yields
them; only ``ground_truth_messages()``, which evaluation calls by name, returns them. So code on
the estimator side cannot read ground truth by accident.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from .. import stamps
from .. import topics as topic_names
from ..errors import RecordingError
from ..geometry.polyline import path_lengths
from ..types import LaserScan
from .recovery import Recovery, readable_copy


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int


def stamp_seconds(msg_header) -> float:
    return msg_header.stamp.sec + 1e-9 * msg_header.stamp.nanosec


class LazyMessage:
    """A message not yet decoded."""

    __slots__ = ("rec", "conn", "raw")

    def __init__(self, rec: "Recording", conn, raw):
        self.rec, self.conn, self.raw = rec, conn, raw

    def get(self):
        return self.rec.decode(self.conn, self.raw)

    def imu_orientation(self) -> np.ndarray:
        """[x, y, z, w] of a sensor_msgs/Imu. A ROS 2 message is read straight from its CDR
        bytes: a sweep brings a hundred IMU readings per robot, and decoding each whole cost
        more than the rest of reading the run. Anything else is decoded in full."""
        if self.rec.reader.is2 and self.conn.msgtype == "sensor_msgs/msg/Imu":
            q = _cdr_imu_orientation(self.raw)
            if q is not None:
                return q
        o = self.get().orientation
        return np.array([o.x, o.y, o.z, o.w])

    def imu_angular_velocity(self) -> Optional[np.ndarray]:
        """[x, y, z] (rad/s) of a sensor_msgs/Imu, read like ``imu_orientation``; None where the
        message says it has none (its covariance's first entry -1, the ROS convention)."""
        values = None
        if self.rec.reader.is2 and self.conn.msgtype == "sensor_msgs/msg/Imu":
            values = _cdr_imu_doubles(self.raw, _ANGULAR_VELOCITY, 4)
        if values is None:
            msg = self.get()
            w = msg.angular_velocity
            values = np.array([w.x, w.y, w.z, msg.angular_velocity_covariance[0]])
        return None if values[3] == -1.0 else values[:3]


# sensor_msgs/Imu after its header, in float64s: orientation (4), its covariance (9), angular
# velocity (3), its covariance (9), ...
_ORIENTATION, _ANGULAR_VELOCITY = 0, 13


def _cdr_imu_orientation(raw: bytes) -> Optional[np.ndarray]:
    return _cdr_imu_doubles(raw, _ORIENTATION, 4)


def _cdr_imu_doubles(raw: bytes, first: int, count: int) -> Optional[np.ndarray]:
    """``count`` float64s from the ``first`` after the header of a CDR-encoded sensor_msgs/Imu:
    after the 4-byte encapsulation header, header.stamp (2 x 4 bytes), header.frame_id (uint32
    length, then that many bytes), then the float64s aligned to 8 from the end of the
    encapsulation header. None if the bytes do not fit that layout."""
    if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    order = "<" if raw[1] == 1 else ">"
    (length,) = struct.unpack_from(order + "I", raw, 12)
    start = 16 + length
    start += -(start - 4) % 8 + 8 * first
    if start + 8 * count > len(raw):
        return None
    return np.array(struct.unpack_from(f"{order}{count}d", raw, start))


class Recording:
    """A recording opened for reading: ``with Recording(path) as rec: ...``.

    ``topics`` maps our topic names (docs/recording.md) to the names a robot recorded them
    under, e.g. ``{"/lead/scan": "/husky1/front_laser"}``: the recording is then read as if
    it used ours."""

    def __init__(self, path: Path | str, topics: Optional[dict[str, str]] = None):
        self.path = Path(path)
        if not self.path.exists():
            raise RecordingError(f"{self.path}: recording not found")
        self._reader: Optional[AnyReader] = None
        self.recovered: Optional[Recovery] = None  # what a file cut short kept (datasets/recovery.py), once open
        self._ours = {recorded: ours for ours, recorded in (topics or {}).items()}  # recorded name -> ours

    def __enter__(self) -> "Recording":
        from .formats import Kind, identify

        kind = identify(self.path)  # names what the path is not, where it is no recording at all
        if kind is not Kind.bag:
            raise RecordingError(
                f"{self.path}: a {kind.value}, not a ROS bag (`platoon-slam map` maps it in its own mode)"
            )
        source, self.recovered = readable_copy(self.path) if self.path.is_file() else (self.path, None)
        try:
            reader = AnyReader([source], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except Exception as err:  # rosbags raises several unrelated types for unreadable files
            raise RecordingError(f"{self.path}: not a readable ROS bag or MCAP file ({err})") from None
        self._reader = reader
        recorded = {c.topic for c in reader.connections}
        for name, ours in self._ours.items():
            if name not in recorded:
                reader.close()
                self._reader = None
                raise RecordingError(
                    f"{self.path}: the topic map names {name} (as {ours}), which is not in the "
                    f"recording; it has {', '.join(sorted(recorded))}"
                )
        return self

    def __exit__(self, *exc) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def reader(self) -> AnyReader:
        if self._reader is None:
            raise RecordingError(f"{self.path}: recording is not open (use it in a with block)")
        return self._reader

    # ------------------------------------------------------------------ listing

    def _all_topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for conn in self.reader.connections:
            topic = self._ours.get(conn.topic, conn.topic)
            prev = out.get(topic)
            count = conn.msgcount + (prev.count if prev else 0)
            out[topic] = TopicInfo(topic, conn.msgtype, count)
        return dict(sorted(out.items()))

    def topics(self) -> dict[str, TopicInfo]:
        """Sensor topics (what a real robot records); ground truth is not listed."""
        return {k: v for k, v in self._all_topics().items() if not topic_names.is_ground_truth(k)}

    def ground_truth_topics(self) -> dict[str, TopicInfo]:
        return {k: v for k, v in self._all_topics().items() if topic_names.is_ground_truth(k)}

    @property
    def start_time(self) -> float:
        return self.reader.start_time * 1e-9

    @property
    def end_time(self) -> float:
        return self.reader.end_time * 1e-9

    # ------------------------------------------------------------------ messages

    def messages(self, topics: Optional[Iterable[str]] = None, lazy: bool = False) -> Iterator[tuple[str, float, Any]]:
        """(topic, bag time in s, message) in time order; ground truth is refused.

        With ``lazy``, the message is a ``LazyMessage`` decoded only when ``.get()`` is called
        (reading a run's 10 Hz state topics then costs little when few are needed)."""
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            fenced = sorted(t for t in wanted if topic_names.is_ground_truth(t))
            if fenced:
                raise RecordingError(
                    f"{self.path}: {fenced[0]} is ground truth; only evaluation reads it, "
                    "through ground_truth_messages()"
                )
            missing = sorted(wanted - set(self.topics()))
            if missing:
                raise RecordingError(f"{self.path}: topic {missing[0]} not in the recording")
        yield from self._read(lambda t: not topic_names.is_ground_truth(t) and (wanted is None or t in wanted), lazy)

    def ground_truth_messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[tuple[str, float, Any]]:
        """Ground-truth topics only: for evaluation, never for the estimator."""
        wanted = None if topics is None else set(topics)
        yield from self._read(lambda t: topic_names.is_ground_truth(t) and (wanted is None or t in wanted))

    def _read(self, keep, lazy: bool = False) -> Iterator[tuple[str, float, object]]:
        ours = self._ours
        conns = [c for c in self.reader.connections if keep(ours.get(c.topic, c.topic))]
        if not conns:
            return
        count, last = 0, None
        messages = self.reader.messages(connections=conns)
        while True:
            try:
                conn, stamp, raw = next(messages)
            except StopIteration:
                return
            except Exception as err:  # a damaged chunk or record, whatever rosbags calls it
                after = "at the start" if last is None else f"after {count} messages (the last at {last:.6f} s)"
                raise RecordingError(f"{self.path}: damaged {after}: {type(err).__name__}: {err}") from None
            count, last = count + 1, stamp * 1e-9
            msg = LazyMessage(self, conn, raw)
            yield ours.get(conn.topic, conn.topic), last, (msg if lazy else msg.get())

    def decode(self, conn, raw):
        try:
            return self.reader.deserialize(raw, conn.msgtype)
        except Exception as err:
            raise RecordingError(f"{self.path}: cannot decode a {conn.msgtype} on {conn.topic} ({err})") from None

    def laser_scans(self, robot: str) -> Iterator[LaserScan]:
        """The robot's scans, each with the servo angle reported at (or last before) its stamp."""
        scan_topic, tilt_topic = topic_names.scan(robot), topic_names.tilt(robot)
        stamps: Any = []
        angles: Any = []
        if tilt_topic in self.topics():
            for _, _, msg in self.messages([tilt_topic]):
                stamps.append(stamp_seconds(msg.header))
                angles.append(float(msg.position[0]))
        order = np.argsort(stamps, kind="stable")
        stamps, angles = np.asarray(stamps)[order], np.asarray(angles)[order]
        for _, _, msg in self.messages([scan_topic]):
            t = stamp_seconds(msg.header)
            k = int(np.searchsorted(stamps, t + 1e-6)) - 1
            yield scan_from_msg(msg, float(angles[k]) if k >= 0 else 0.0)


def scan_from_msg(msg, tilt: float) -> LaserScan:
    """A sensor_msgs/LaserScan as a LaserScan record, with the servo angle that goes with it."""
    return LaserScan(
        stamp_seconds(msg.header),
        msg.header.frame_id,
        float(msg.angle_min),
        float(msg.angle_increment),
        float(msg.range_min),
        float(msg.range_max),
        np.asarray(msg.ranges, dtype=np.float64),
        tilt,
        stamps.from_msg(msg.header.stamp),
    )


def _path_length(xyz: list) -> float:
    return float(path_lengths(np.array(xyz).reshape(-1, 3))[-1]) if xyz else 0.0


def summarize(path: Path | str) -> dict:
    """What `platoon-slam info` prints: topics, counts, duration, path lengths, cycles."""
    with Recording(path) as rec:
        sensor_topics = rec.topics()
        gt_topics = rec.ground_truth_topics()
        robots = sorted({t.split("/")[1] for t in sensor_topics if t.endswith("/odom")}, key=lambda r: (r != "lead", r))
        odom_xyz: dict[str, list] = {r: [] for r in robots}
        cycles = set()
        odom_topics = [topic_names.odom(r) for r in robots]
        wanted = odom_topics + ([topic_names.PHASE] if topic_names.PHASE in sensor_topics else [])
        for topic, _, msg in rec.messages(wanted):
            if topic == topic_names.PHASE:
                cycles.add(json.loads(msg.data).get("cycle"))
            else:
                p = msg.pose.pose.position
                odom_xyz[topic.split("/")[1]].append((p.x, p.y, p.z))
        summary = {
            "path": str(rec.path),
            "duration_s": rec.end_time - rec.start_time,
            "start_time": rec.start_time,
            "topics": [vars(t) for t in sensor_topics.values()],
            "robots": robots,
            "cycles": len(cycles),
            "odometry_path_m": {r: _path_length(v) for r, v in odom_xyz.items()},
        }
        if rec.recovered is not None:
            summary["recovered"] = rec.recovered.as_dict()
        if gt_topics:
            summary["ground_truth"] = _ground_truth_summary(rec, robots)
    return summary


def _ground_truth_summary(rec: Recording, robots: list[str]) -> dict:
    xyz: dict[str, list] = {r: [] for r in robots}
    world = None
    limits = [0, 0]
    for topic, _, msg in rec.ground_truth_messages():
        if topic == topic_names.GT_WORLD:
            world = json.loads(msg.data)
        elif topic == topic_names.GT_PLATOON:
            entry = json.loads(msg.data)
            limits[0] += 1
            limits[1] += int(not entry["within_limits"] or entry["panel_beams"] == 0)
        elif topic.endswith("/pose"):
            robot = topic[len(topic_names.GROUND_TRUTH_PREFIX) :].split("/")[0]
            p = msg.pose.position
            xyz.setdefault(robot, []).append((p.x, p.y, p.z))
    return {
        "world": None if world is None else {"name": world["name"], "length_m": world["length_m"]},
        "path_m": {r: _path_length(v) for r, v in xyz.items()},
        "panel_scans": limits[0],
        "panel_scans_outside_limits": limits[1],
    }
