"""3DTK scans (the Osnabrück "Robotic 3D Scan Repository" format): ``scanNNN.3d`` or
``scanNNN.asc`` (optionally ``.gz``), one point a line, ``x y z`` (further columns ignored), and
``scanNNN.pose``: ``x y z`` then ``rx ry rz``, the scan's initial pose estimate.

3DTK's frame is left-handed, y up, z forward, x right, in centimetres, the rotation in degrees
composed as 3DTK's EulerToMatrix4. Ours is right-handed, z up, x forward, in metres: a point
p becomes C p / 100 with C = [[0, 0, 1], [-1, 0, 0], [0, 1, 0]] (a reflection, det -1), and a
pose (M, t) becomes (C M C^-1, C t / 100), a proper rotation.
"""

from __future__ import annotations

import gzip
import math
import warnings
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..formats.text import read_text

C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
CM = 0.01
_NAME = re.compile(r"^scan(\d+)\.(3d|asc)(\.gz)?$")


@dataclass
class Scan3D:
    index: int
    path: Path
    initial: np.ndarray  # (4, 4) our frame, metres

    def points(self) -> np.ndarray:
        """(N, 3) in the scanner's frame, ours (m)."""
        return read_points(self.path) @ C.T * CM


def euler_to_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """3DTK's EulerToMatrix4 (angles in radians), as a 3 x 3 row-major matrix."""
    sx, cx, sy, cy, sz, cz = math.sin(rx), math.cos(rx), math.sin(ry), math.cos(ry), math.sin(rz), math.cos(rz)
    column_major = [
        cy * cz,
        sx * sy * cz + cx * sz,
        -cx * sy * cz + sx * sz,
        -cy * sz,
        -sx * sy * sz + cx * cz,
        cx * sy * sz + sx * cz,
        sy,
        -sx * cy,
        cx * cy,
    ]
    return np.array(column_major).reshape(3, 3).T


def pose_from_3dtk(values: list[float]) -> np.ndarray:
    """Our 4 x 4 pose (m) from a .pose file's six numbers (cm, degrees)."""
    t, angles = np.array(values[:3]), np.radians(values[3:6])
    T = np.eye(4)
    T[:3, :3] = C @ euler_to_matrix(*angles) @ C.T  # C^-1 = C^T
    T[:3, 3] = C @ t * CM
    return T


def _open(path: Path):
    return gzip.open(path, "rt", encoding="ascii") if path.suffix == ".gz" else open(path, encoding="ascii")


def read_points(path: Path) -> np.ndarray:
    """The x y z columns of a 3DTK scan file (3DTK's frame, cm)."""
    try:
        with _open(path) as f:
            with warnings.catch_warnings():  # an empty file is refused below, by name
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(f, usecols=(0, 1, 2), ndmin=2, comments="#")
    except (OSError, EOFError, gzip.BadGzipFile, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot read 3DTK scan ({type(err).__name__}: {err})") from None
    except ValueError as err:
        raise RecordingError(f"{path}: not x y z numbers ({err})") from None
    if not len(data):
        raise RecordingError(f"{path}: no points")
    if not np.isfinite(data).all():
        raise RecordingError(f"{path}: a coordinate is not finite")
    if len(data) >= 100 and np.median(np.linalg.norm(data, axis=1)) < 20.0:
        # A scanner's returns lie metres away: a median under 20 "cm" is a file in metres.
        raise RecordingError(
            f"{path}: the median point is {np.median(np.linalg.norm(data, axis=1)):.2f} from the "
            "scanner; 3DTK scans are in centimetres (this looks like metres)"
        )
    return data


def read_pose(path: Path) -> np.ndarray:
    try:
        values = [float(v) for v in read_text(path, "3DTK pose", RecordingError).split()]
    except ValueError:
        raise RecordingError(f"{path}: a field is not a number") from None
    if len(values) != 6 or not all(map(math.isfinite, values)):
        raise RecordingError(f"{path}: expected x y z (cm) and rx ry rz (degrees), found {len(values)} values")
    return pose_from_3dtk(values)


def has_scans(folder: Path | str) -> bool:
    """Whether ``folder`` holds scanNNN.3d or .asc files."""
    return any(_NAME.match(p.name) for p in Path(folder).iterdir())


def scans(folder: Path | str) -> list[Scan3D]:
    """Every scanNNN file in ``folder`` with its pose, in index order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"{folder}: not a folder of 3DTK scans")
    found = []
    for path in sorted(folder.iterdir()):
        match = _NAME.match(path.name)
        if match is None:
            continue
        pose = folder / f"scan{match.group(1)}.pose"
        if not pose.is_file():
            raise RecordingError(f"{path}: no {pose.name} beside it (the scan's initial pose)")
        found.append(Scan3D(int(match.group(1)), path, read_pose(pose)))
    if not found:
        raise RecordingError(f"{folder}: no scanNNN.3d or scanNNN.asc files")
    return sorted(found, key=lambda s: s.index)
