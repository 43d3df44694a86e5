"""Statistics of 2D range scans that compare a laser model with a real sensor's logs.

All are computed from neighbouring beams only, so they need no ground truth and apply to any
scene: the random range noise on smooth surfaces, the rate of invalid readings there, and the
behaviour at depth edges (mixed pixels lying between the two surfaces, invalid readings).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SMOOTH = 0.05  # |r[k-1] - r[k+1]| below this: a smooth surface (m)
EDGE = 0.3  # |r[k-1] - r[k+1]| above this: a depth edge (m)
MARGIN = 0.1  # a mixed pixel lies this far inside the gap between the two surfaces (m)


@dataclass(frozen=True)
class LaserStatistics:
    noise_sigma: dict[tuple[float, float], float]  # range band -> sigma (m)
    invalid_on_smooth: float  # fraction of invalid readings between two close valid ones
    mixed_at_edges: float  # fraction of valid readings at an edge lying inside the gap
    invalid_at_edges: float
    edges: int


def compute(ranges: np.ndarray, bands=((0.25, 1.0), (1.0, 2.0), (2.0, 4.0))) -> LaserStatistics:
    """``ranges``: (scans, beams) in metres, invalid readings as NaN or +-inf."""
    v = np.where(np.isfinite(ranges), ranges, np.nan)
    a, b, c = v[:, :-2], v[:, 1:-1], v[:, 2:]
    both = np.isfinite(a) & np.isfinite(c)
    with np.errstate(invalid="ignore"):
        gap = np.abs(a - c)
        smooth, edge = both & (gap < SMOOTH), both & (gap > EDGE)
        d2 = a - 2 * b + c
        sigma = {}
        for lo, hi in bands:
            x = d2[smooth & np.isfinite(b) & (b > lo) & (b < hi) & (np.abs(d2) < SMOOTH)]
            # MAD of the second difference; Var(d2) = 6 sigma^2 for independent noise.
            sigma[(lo, hi)] = (
                float(1.4826 * np.median(np.abs(x - np.median(x))) / np.sqrt(6)) if len(x) else float("nan")
            )
        near, far = np.fmin(a, c), np.fmax(a, c)
        valid_edge = edge & np.isfinite(b)
        mixed = valid_edge & (b > near + MARGIN) & (b < far - MARGIN)
    return LaserStatistics(
        noise_sigma=sigma,
        invalid_on_smooth=float(np.mean(~np.isfinite(b[smooth]))) if smooth.any() else float("nan"),
        mixed_at_edges=float(mixed.sum() / max(valid_edge.sum(), 1)),
        invalid_at_edges=float(np.mean(~np.isfinite(b[edge]))) if edge.any() else float("nan"),
        edges=int(edge.sum()),
    )
