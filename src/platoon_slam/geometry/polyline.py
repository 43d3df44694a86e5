"""Polylines: densified, and the distance along them."""

from __future__ import annotations

import numpy as np


def resample_polyline(points: np.ndarray, spacing: float, closed: bool = False) -> np.ndarray:
    """Densify a polyline to at most ``spacing`` between points, keeping every vertex (so the
    length is unchanged). A closed polyline does not repeat its first point at the end."""
    pts = np.vstack([points, points[:1]]) if closed else np.asarray(points, float)
    out = []
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        out.append(a + (b - a) * (np.arange(n)[:, None] / n))
    if not closed:
        out.append(pts[-1:])
    return np.vstack(out)


def path_lengths(path: np.ndarray) -> np.ndarray:
    """Distance travelled up to each point of a path of positions (N, d) or poses (N, 4, 4)."""
    points = path[:, :3, 3] if path.ndim == 3 else path
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])
