"""UTIAS MR.CLAM data sets (Leung et al., IJRR 2011): five real robots with odometry, camera
range-bearing measurements of each other and of landmarks, and Vicon ground truth.

Files in a data set's folder: ``newRobotK_Odometry.txt`` (t v omega), ``newRobotK_Measurement.txt``
(t barcode range bearing), ``newRobotK_Groundtruth.txt`` (t x y theta), ``Barcodes.dat``
(subject -> barcode; subjects 1-5 are the robots), ``Landmark_Groundtruth.dat`` (barcode x y
...). Comment lines start with '#'.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError

log = logging.getLogger(__name__)

ROBOTS = 5


@dataclass
class Robot:
    odometry: np.ndarray  # (N, 3) t, v (m/s), omega (rad/s)
    measurements: np.ndarray  # (M, 4) t, subject (1-5 robots, 6- landmarks), range (m), bearing (rad)
    truth: np.ndarray  # (K, 4) t, x, y, theta (Vicon)


@dataclass
class DataSet:
    path: Path
    robots: list[Robot]  # robot k + 1 at index k
    landmarks: dict[int, np.ndarray]  # subject -> (x, y)


def _table(path: Path, columns: int, timed: bool = True) -> np.ndarray:
    try:
        rows = [
            line.split() for line in path.read_text().splitlines() if line.strip() and not line.lstrip().startswith("#")
        ]
    except OSError as err:
        raise RecordingError(f"{path}: cannot read ({err.strerror})") from None
    for number, row in enumerate(rows, start=1):
        if len(row) < columns:
            raise RecordingError(f"{path}: data row {number} has {len(row)} fields, {columns} expected")
    try:
        table = np.array([row[:columns] for row in rows], dtype=float).reshape(-1, columns)
    except ValueError:
        raise RecordingError(f"{path}: a field is not a number") from None
    if not np.isfinite(table).all():
        raise RecordingError(f"{path}: a value is not finite")
    if timed and len(table) > 1 and np.any(np.diff(table[:, 0]) < 0):
        raise RecordingError(f"{path}: time goes backwards at data row {int(np.argmax(np.diff(table[:, 0]) < 0)) + 2}")
    return table


def is_mrclam(folder: Path | str) -> bool:
    """Whether ``folder`` holds an MR.CLAM data set's barcodes and first robot's odometry."""
    folder = Path(folder)
    return (folder / "Barcodes.dat").is_file() and (folder / "newRobot1_Odometry.txt").is_file()


def read(folder: Path | str) -> DataSet:
    folder = Path(folder)
    barcodes = {int(b): int(s) for s, b in _table(folder / "Barcodes.dat", 2, timed=False)}
    # Keyed by barcode (as the measurements are), which overlaps the subject numbers: 7 is a
    # barcode of subject 8 and itself a subject.
    landmarks = {
        barcodes[int(row[0])]: row[1:3]
        for row in _table(folder / "Landmark_Groundtruth.dat", 3, timed=False)
        if int(row[0]) in barcodes
    }
    robots = []
    for k in range(1, ROBOTS + 1):
        measured = _table(folder / f"newRobot{k}_Measurement.txt", 4)
        subjects = np.array([barcodes.get(int(b), -1) for b in measured[:, 1]], float)
        if (subjects < 0).any():  # a barcode no subject carries (a misreading): left out, counted
            log.info("robot %d: %d measurements of unknown barcodes left out", k, int((subjects < 0).sum()))
        measured = np.column_stack([measured[:, 0], subjects, measured[:, 2:4]])[subjects > 0]
        robots.append(
            Robot(
                _table(folder / f"newRobot{k}_Odometry.txt", 3),
                measured,
                _table(folder / f"newRobot{k}_Groundtruth.txt", 4),
            )
        )
    return DataSet(folder, robots, landmarks)
