"""The wheels' systematic error, learnt from the registration as the run goes.

Slip in sand, a tyre worn or loaded unlike the other, a wheel radius off the spec sheet: wheel
odometry errs the same way step after step (Borenstein and Feng's systematic errors, UMBmark
1996): its steps too long or too short by a ratio, its heading drifting by so much per metre
driven. Where ICP registers a step the difference is measured; where ICP is refused (an open
field, a blinded scan) the step is the wheels' alone, and their systematic part is what breaks a
map: a 2°/m drift over the refused steps of a long run turns its loops by tens of degrees. So
each step's odometry is corrected by a fit of the step scale and the heading drift over the last
steps that have both, each term only where it stands clear of its own uncertainty: calibrated
wheels are left as they are.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..geometry import se2

CLEAR = 3.0  # a term is used where it is this many standard errors from zero
MIN_PAIRS = 20
MOVED_M = 0.01  # steps shorter than this say nothing of the forward scale


class WheelDrift:
    """The wheels' systematic error as a windowed, outlier-trimmed least-squares fit of their
    steps against ICP's: each step ``scale`` times as long, the heading drifting ``drift_per_m``
    a metre driven forward (unequal wheels). ICP's steps are the regressors, the precise side:
    against the wheels' noisy ones a slope shrinks towards zero (regression dilution). A turn
    scale (a wrong axle length) as a third term changed no log beyond its run-to-run spread
    (docs/real-data.md) and is left out."""

    def __init__(self, window: int):
        self.pairs: deque = deque(maxlen=window)  # (odometry x, y, theta, ICP x, y, theta)
        self.scale, self.drift_per_m = 1.0, 0.0

    def add(self, odometry_step: np.ndarray, icp_step: np.ndarray) -> None:
        """A step both measured (raw odometry, ICP; SE(2)); the fit follows it."""
        self.pairs.append((*se2.to_xytheta(odometry_step), *se2.to_xytheta(icp_step)))
        if len(self.pairs) >= MIN_PAIRS:
            self._fit(np.array(self.pairs))

    def corrected(self, odometry_step: np.ndarray) -> np.ndarray:
        """The odometry's step with the systematic error taken out."""
        x, y, th = se2.to_xytheta(odometry_step)
        x, y = x / self.scale, y / self.scale
        return se2.from_xytheta(x, y, th - self.drift_per_m * x)

    def _fit(self, p: np.ndarray) -> None:
        turn_error = (p[:, 2] - p[:, 5] + math.pi) % (2 * math.pi) - math.pi
        (self.drift_per_m,) = _clear_terms(p[:, 3:4], turn_error)
        moved = np.abs(p[:, 3]) > MOVED_M
        if moved.sum() >= MIN_PAIRS:
            (scale,) = _clear_terms(p[moved, 3:4], p[moved, 0] - p[moved, 3])
            self.scale = 1.0 + scale


def _clear_terms(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least squares b ≈ A c, refit without the residuals beyond 3 robust σ (an ICP in a wrong
    minimum, a wheel glitch); each coefficient zeroed unless CLEAR standard errors from zero, or
    where its column is empty (the robot turned on the spot only)."""
    c = np.zeros(A.shape[1])
    present = np.einsum("ij,ij->j", A, A) > 1e-8
    if present.any():
        c[present] = _clear_fit(A[:, present], b)
    return c


def _clear_fit(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    keep = np.ones(len(b), dtype=bool)
    for _ in range(2):
        c, *_ = np.linalg.lstsq(A[keep], b[keep], rcond=None)
        r = b - A @ c
        spread = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        keep = np.abs(r) <= 3.0 * max(spread, 1e-9)
        if keep.sum() <= A.shape[1] + 2:
            return np.zeros(A.shape[1])
    c, *_ = np.linalg.lstsq(A[keep], b[keep], rcond=None)
    r = b[keep] - A[keep] @ c
    normal = A[keep].T @ A[keep]
    if np.linalg.cond(normal) > 1e12:
        return np.zeros(A.shape[1])
    variance = float(r @ r) / (keep.sum() - A.shape[1])
    se = np.sqrt(np.diag(np.linalg.inv(normal)) * variance)
    return np.where(np.abs(c) > CLEAR * se, c, 0.0)
