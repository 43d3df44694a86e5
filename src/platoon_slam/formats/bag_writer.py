"""Writes a ROS 2 bag (MCAP storage) with rosbags: standard message types, no ROS install.

The bag is written into a temporary folder beside the destination and moved into place only
when the run succeeds, so a failed run never leaves a recording that looks complete.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ..errors import RecordingError

log = logging.getLogger(__name__)
EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z: simulated time starts here, for every run
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
COMPRESSIONS = ("zstd", "none")
T = TYPESTORE.types


def ros_time(t: float, epoch: float = EPOCH):
    ns = int(round((epoch + t) * 1e9))
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(t: float, frame_id: str, epoch: float = EPOCH):
    return T["std_msgs/msg/Header"](stamp=ros_time(t, epoch), frame_id=frame_id)


def header_ns(ns: int, frame_id: str):
    """A header stamped at ``ns`` nanoseconds since the Unix epoch, exactly."""
    ns = int(ns)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame_id
    )


def pose_msg(position, quat):
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3])
        ),
    )


def transform_msg(header_msg, child: str, pose: np.ndarray):
    """A geometry_msgs/TransformStamped: ``pose`` (4, 4) is the child frame in the header's."""
    from ..geometry import rotations

    q = rotations.to_quaternion(pose[:3, :3])
    return T["geometry_msgs/msg/TransformStamped"](
        header=header_msg,
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=vector3(pose[:3, 3]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        ),
    )


def tf_message(transforms: list):
    return T["tf2_msgs/msg/TFMessage"](transforms=transforms)


# What tf2's static broadcaster offers and `ros2 bag record` records for /tf_static, so that a
# player republishes it latched: late subscribers (RViz, Foxglove's bridge) still get the mounts.
LATCHED = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    False,
)


def vector3(v):
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def covariance(diag) -> np.ndarray:
    n = len(diag)
    return np.diag(np.asarray(diag, dtype=np.float64)).reshape(n * n)


class BagRecorder:
    """Context manager: ``with BagRecorder(path) as rec: rec.write(topic, msgtype, msg, t)``.

    ``path`` ending in ``.mcap`` gives a single MCAP file; any other path a rosbag2 folder.
    Times passed to ``write`` are seconds after ``epoch`` (0 for absolute Unix times).
    ``compression``: "zstd" compresses the MCAP's chunks (as `ros2 bag record` does with its
    zstd storage presets; rosbags, the mcap library and Foxglove read them), "none" does not.
    """

    def __init__(self, path: Path, epoch: float = EPOCH, compression: str = "zstd"):
        if compression not in COMPRESSIONS:
            raise RecordingError(
                f"{path}: unknown compression '{compression}'; expected one of {', '.join(COMPRESSIONS)}"
            )
        self.path = Path(path)
        self.epoch = epoch
        self.compression = compression
        self.counts: dict[str, int] = {}
        self._connections: dict[str, Any] = {}
        self._tmp: Path | None = None
        self._writer: Writer | None = None

    def __enter__(self) -> "BagRecorder":
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=parent))
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot write here ({err.strerror})") from None
        bag_dir = self._tmp / (self.path.stem if self.path.suffix == ".mcap" else self.path.name)
        self._writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        if self.compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._bag_dir = bag_dir
        return self

    def write(self, topic: str, msgtype: str, msg, t: float, latched: bool = False) -> None:
        """``latched``: the topic is offered transient-local (as /tf_static is), recorded in its QoS."""
        self.write_at(topic, msgtype, msg, int(round((self.epoch + t) * 1e9)), latched)

    def write_at(self, topic: str, msgtype: str, msg, ns: int, latched: bool = False) -> None:
        """As ``write``, logged at ``ns`` nanoseconds since the Unix epoch (a recording's own stamps)."""
        assert self._writer is not None, "write inside the recorder's with block"
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[LATCHED] if latched else ()
            )
            self._connections[topic] = conn
        self._writer.write(conn, int(ns), TYPESTORE.serialize_cdr(msg, msgtype))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._writer is not None and self._tmp is not None
        try:
            self._writer.close()
            if exc_type is None:
                self._move_into_place()
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def _move_into_place(self) -> None:
        source = self._bag_dir / f"{self._bag_dir.name}.mcap" if self.path.suffix == ".mcap" else self._bag_dir
        try:
            if self.path.is_dir():
                shutil.rmtree(self.path)
            elif self.path.exists():
                self.path.unlink()
            source.replace(self.path)
        except OSError as err:
            raise RecordingError(
                f"{self.path}: cannot move the finished recording into place ({err.strerror})"
            ) from None
        log.info("wrote %s (%d messages)", self.path, sum(self.counts.values()))
