"""A robot's gyro between sweeps: the rotation it turned through while it moved.

The platoon moves one robot at a time and both stand still through the lead's sweep, so the
procedure itself says when each gyro reads only its bias and noise: the mean of those readings
is the bias (a zero-velocity update at every stand-still), their spread the noise. A move's
rotation is the rates, less the bias, integrated over the robot's own move phase only (the
noise of the stand-stills between is left out). Its σ follows from the same readings: the
noise integrated over the move, and the bias's own uncertainty over the move's duration.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import rotations

MIN_STILL = 20  # stand-still readings needed before a bias is trusted
MAX_GAP = 0.5  # s between readings in a move beyond which its rotation is not known
MAX_RATE = 35.0  # rad/s (2000 deg/s, the widest MEMS range): beyond it, or not finite, a corrupt reading


@dataclass(frozen=True)
class GyroTurn:
    """The rotation a robot's gyro measured over its move in one cycle (body frame, from the
    pose at the previous sweep to the pose at this one)."""

    rotation: np.ndarray  # (3, 3)
    sigma: np.ndarray  # (3,) rad per axis: integrated noise and the bias's uncertainty
    seconds: float  # the move's duration
    samples: int  # readings integrated

    @property
    def angle(self) -> float:
        """How far it turned (rad)."""
        return float(np.linalg.norm(rotations.so3_log(self.rotation)))


class GyroIntegrator:
    """One robot's gyro readings: the stand-still ones of the last ``window`` seconds give the
    bias and noise; the ones of a move are kept until ``turn`` integrates them."""

    def __init__(self, window: float = 300.0):
        self.window = window
        self._still: deque[tuple[float, np.ndarray]] = deque()
        self._sums = np.zeros((2, 3))  # of the stand-still rates and of their squares
        self._move: list[tuple[float, np.ndarray]] = []  # (dt, rate) of the move so far
        self._last: Optional[float] = None  # stamp of the previous reading
        self._gap = False  # a reading was missing inside the move

    def add(self, t: float, rate: Optional[np.ndarray], moving: bool) -> None:
        """A reading at ``t`` (s); ``rate`` None: the message had none (a corrupt one counts
        as none, so that it cannot poison the bias)."""
        dt = None if self._last is None else t - self._last
        self._last = t
        if rate is None or not np.all(np.abs(rate) <= MAX_RATE):  # NaN fails the test too
            self._gap |= moving
            return
        if moving:
            if dt is None or not 0.0 < dt <= MAX_GAP:
                self._gap = True
            else:
                self._move.append((dt, rate))
            return
        self._still.append((t, rate))
        self._sums += (rate, rate**2)
        while self._still[0][0] < t - self.window:
            _, old = self._still.popleft()
            self._sums -= (old, old**2)

    def turn(self) -> Optional[GyroTurn]:
        """The rotation of the move since the last call, or None where there was no move, a
        gap in it, or too few stand-still readings to know the bias. Starts the next move."""
        move, gap = self._move, self._gap
        self._move, self._gap = [], False
        if not move or gap or len(self._still) < MIN_STILL:
            return None
        n = len(self._still)
        bias = self._sums[0] / n
        spread = np.sqrt(np.maximum(self._sums[1] - n * bias**2, 0.0) / (n - 1))
        dts = np.array([dt for dt, _ in move])
        steps = Rotation.from_rotvec((np.array([rate for _, rate in move]) - bias) * dts[:, None]).as_matrix()
        rotation = np.eye(3)
        for step in steps:
            rotation = rotation @ step
        seconds = float(dts.sum())
        # noise: each reading's spread over its interval; bias: its standard error over the move
        sigma = spread * math.sqrt(float(np.sum(dts**2)) + seconds**2 / n)
        return GyroTurn(rotation, sigma, seconds, len(move))
