"""Hokuyo URG-04LX logs in the CoreSLAM / BreezySLAM text format (e.g. exp1.dat, exp2.dat).

One scan a line, whitespace-separated: field 0 a timestamp in microseconds, fields 2 and 3 the
left and right wheel-encoder ticks, fields 24..705 the 682 ranges in millimetres over 240
degrees; 0 means no return and values below 20 are the sensor's error codes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..formats.text import read_text

FIELDS = 707
FIRST_RANGE, BEAMS = 24, 682
ERROR_CODE_LIMIT_MM = 20


@dataclass(frozen=True)
class UrgLog:
    stamps: np.ndarray  # s
    encoders: np.ndarray  # (N, 2) ticks, left and right
    ranges: np.ndarray  # (N, 682) m; NaN for no return or an error code
    angles: np.ndarray  # beam angles (rad), REP-103, 240 degrees centred on x
    stamps_ns: np.ndarray  # the log's whole microseconds, exactly, as nanoseconds


def is_urg04lx(path: Path | str) -> bool:
    """Whether the file's first line has the log's 707 numeric fields."""
    try:
        with open(path, encoding="ascii") as f:
            fields = f.readline().split()
        if len(fields) != FIELDS:
            return False
        [float(v) for v in fields]
        return True
    except (OSError, UnicodeDecodeError, ValueError):
        return False


def read(path: Path | str) -> UrgLog:
    path = Path(path)
    lines = read_text(path, "URG-04LX log", RecordingError).split("\n")
    rows = []
    for number, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != FIELDS:
            raise RecordingError(f"{path}:{number}: expected {FIELDS} fields, found {len(fields)}")
        rows.append(fields)
    if not rows:
        raise RecordingError(f"{path}: no scans")
    try:
        data = np.array(rows, dtype=np.float64)
    except ValueError:
        raise RecordingError(f"{path}: a field is not a number") from None
    mm = data[:, FIRST_RANGE : FIRST_RANGE + BEAMS]
    ranges = np.where(mm >= ERROR_CODE_LIMIT_MM, mm / 1000.0, np.nan)
    step = 2 * np.pi / 1024
    angles = (np.arange(BEAMS) - (BEAMS - 1) / 2) * step
    return UrgLog(data[:, 0] * 1e-6, data[:, 2:4], ranges, angles, data[:, 0].astype(np.int64) * 1000)


def wheel_odometry(
    encoders: np.ndarray, wheel_radius: float, half_axle: float, ticks_per_revolution: float
) -> np.ndarray:
    """(N, 3) poses [x, y, theta] integrated from (N, 2) cumulative left and right ticks, the
    first at the origin (midpoint rule: each step moves along the mean of its two headings)."""
    metres = np.diff(np.asarray(encoders, float), axis=0) * (2 * np.pi * wheel_radius / ticks_per_revolution)
    forward = metres.mean(axis=1)
    turn = (metres[:, 1] - metres[:, 0]) / (2 * half_axle)
    theta = np.concatenate([[0.0], np.cumsum(turn)])
    heading = theta[:-1] + turn / 2
    x = np.concatenate([[0.0], np.cumsum(forward * np.cos(heading))])
    y = np.concatenate([[0.0], np.cumsum(forward * np.sin(heading))])
    return np.column_stack([x, y, theta])
