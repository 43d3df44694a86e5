"""TUM RGB-D trajectory format: `timestamp tx ty tz qx qy qz qw` a line (evo, rpg tools)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import stamps as timestamps
from ..errors import PlatoonSlamError
from ..geometry import rotations
from . import atomic
from .text import read_text


def write(path: Path | str, stamps: np.ndarray, poses: np.ndarray) -> None:
    """``poses``: (N,4,4) SE(3) or (N,3,3) SE(2) (lifted to z = 0); ``stamps``: integer
    nanoseconds (written exactly, all nine decimals) or float seconds."""
    integer = np.issubdtype(np.asarray(stamps).dtype, np.integer)
    rows = []
    for t, pose in zip(stamps, poses):
        if pose.shape == (3, 3):
            rot = rotations.rot_z(np.arctan2(pose[1, 0], pose[0, 0]))
            trans = [pose[0, 2], pose[1, 2], 0.0]
        else:
            rot, trans = pose[:3, :3], pose[:3, 3]
        q = rotations.to_quaternion(rot)
        rows.append(
            f"{timestamps.to_text(t) if integer else f'{t:.9f}'} {trans[0]:.6f} {trans[1]:.6f} {trans[2]:.6f} "
            f"{q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}"
        )
    try:
        atomic.write_text(path, "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n")
    except OSError as err:
        raise PlatoonSlamError(f"{path}: cannot write trajectory ({err.strerror})") from None


def read(path: Path | str, nanoseconds: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (N,), poses (N,4,4)) from a TUM file; comments and blank lines skipped. The
    stamps in float seconds, or with ``nanoseconds`` exactly as written, as integers."""
    stamps, poses = [], []
    lines = read_text(path, "TUM trajectory").splitlines()
    for number, line in enumerate(lines, start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise PlatoonSlamError(f"{path}:{number}: expected 8 fields (t x y z qx qy qz qw), found {len(fields)}")
        try:
            t, x, y, z, qx, qy, qz, qw = map(float, fields)
            if nanoseconds:
                t = timestamps.from_text(fields[0])
        except ValueError:
            raise PlatoonSlamError(f"{path}:{number}: a field is not a number") from None
        pose = np.eye(4)
        pose[:3, :3] = rotations.from_quaternion([qx, qy, qz, qw])
        pose[:3, 3] = (x, y, z)
        stamps.append(t)
        poses.append(pose)
    return np.array(stamps, dtype=np.int64 if nanoseconds else float), np.array(poses).reshape(-1, 4, 4)
