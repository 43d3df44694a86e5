"""What a path holds, recognised by content (never by name alone): `open_dataset(path)` (exported
as `datasets.open`) gives a Dataset whose kind picks the reader and the mode that maps it, or a
one-line answer naming what it is not when it is none of them."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from ..errors import RecordingError

MCAP_MAGIC = b"\x89MCAP"
ROS1_MAGIC = b"#ROSBAG V2.0"
SQLITE_MAGIC = b"SQLite format 3\x00"


class Kind(str, Enum):
    bag = "ROS bag"  # MCAP, ROS 1 .bag, ROS 2 .db3 or a rosbag2 folder: the platoon's recording
    carmen = "CARMEN log"
    urg04lx = "URG-04LX log"
    threedtk = "3DTK scans"
    mrclam = "MR.CLAM data set"


@dataclass(frozen=True)
class Dataset:
    """A recording or log, identified: where it is and what it is."""

    path: Path
    kind: Kind


def open_dataset(path: Path | str) -> Dataset:
    """The data at ``path``, identified by content; RecordingError saying what it is not otherwise."""
    return Dataset(Path(path), identify(path))


def identify(path: Path | str) -> Kind:
    """The kind of recording at ``path``; RecordingError saying what it is not otherwise."""
    from . import carmen, mrclam, threedtk, urg04lx

    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return Kind.bag
        if threedtk.has_scans(path):
            return Kind.threedtk
        if mrclam.is_mrclam(path):
            return Kind.mrclam
        inside = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3", ".bag"))
        hint = f"; it holds {', '.join(inside[:3])}: give that file" if inside else ""
        raise RecordingError(
            f"{path}: not a recording: the folder holds no metadata.yaml (a rosbag2 folder) and "
            f"no scanNNN.3d or .asc files with their .pose (3DTK scans), no Barcodes.dat with "
            f"newRobotK_*.txt (MR.CLAM){hint}"
        )
    with open(path, "rb") as f:
        head = f.read(16)
    if not head:
        raise RecordingError(f"{path}: the file is empty")
    if head.startswith((MCAP_MAGIC, ROS1_MAGIC, SQLITE_MAGIC)):
        return Kind.bag
    if carmen.is_carmen(path):
        return Kind.carmen
    if urg04lx.is_urg04lx(path):
        return Kind.urg04lx
    raise RecordingError(
        f"{path}: not a recording platoon-slam reads: not a ROS bag (no MCAP, ROS 1 or SQLite "
        "header), not a CARMEN log (no FLASER, ROBOTLASER1, RAWLASER or ODOM line before other "
        f"text), not a URG-04LX log (expected {urg04lx.FIELDS} numbers on the first line)"
    )
