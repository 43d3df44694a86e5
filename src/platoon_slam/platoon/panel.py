"""Target panel detection in the follower's 2D scan (paper Sec. 3.2).

The scan is cut into runs of similar consecutive ranges. A run is the panel when it is as wide
as the panel, straight, stands in front of what lies beside it, and is where the previous
estimate says the robot ahead should be. Beams are returned as [rho_i, alpha_i] tuples with
REP-103 angles (the paper's alpha is this plus pi/2, see ``paper_bearing``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..config import PanelDetectorConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PanelObservation:
    """The panel's points in the laser frame and the line fitted to them."""

    ranges: np.ndarray  # rho_i
    angles: np.ndarray  # alpha_i (REP-103: 0 straight ahead, positive to the left)
    points: np.ndarray  # (K, 2) [dx_i, dy_i]
    centre: np.ndarray  # centre of the panel's face (m), corrected for a covered edge
    normal: np.ndarray  # unit normal of the face pointing away from the laser
    width: float  # visible width
    rms: float
    occluded: bool  # one edge was covered by something nearer


def _runs(ranges: np.ndarray, cfg: PanelDetectorConfig) -> list[np.ndarray]:
    """Beam indices of each run of similar consecutive ranges; a run bridges up to
    ``max_gap`` invalid beams (dropouts) when the ranges on both sides agree."""
    valid = np.isfinite(ranges) & (ranges > 0) & (ranges <= cfg.max_range)
    runs: list[np.ndarray] = []
    current: list = []
    last = None
    for k in np.flatnonzero(valid):
        r = ranges[k]
        if (
            last is not None
            and k - last - 1 <= cfg.max_gap
            and abs(r - ranges[last]) <= cfg.jump + cfg.jump_fraction * r
        ):
            current.append(k)
        else:
            if current:
                runs.append(np.array(current))
            current = [k]
        last = k
    if current:
        runs.append(np.array(current))
    return [run for run in runs if len(run) >= cfg.min_points]


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Total least squares: (centroid, unit direction, RMS distance); right at any slope."""
    centroid = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - centroid, full_matrices=False)
    rms = float(s[1] / np.sqrt(len(points))) if len(s) > 1 else 0.0
    return centroid, vt[0], rms


def _side_is_nearer(ranges, k, r_edge, cfg) -> bool:
    """True if the beam beside the run is nearer (an occluder), False if farther or empty."""
    if k < 0 or k >= len(ranges) or not np.isfinite(ranges[k]) or ranges[k] <= 0:
        return False
    return bool(ranges[k] < r_edge - (cfg.jump + cfg.jump_fraction * r_edge))


def detect(
    ranges: np.ndarray,
    angles: np.ndarray,
    width: float,
    cfg: PanelDetectorConfig = PanelDetectorConfig(),
    predicted: Optional[np.ndarray] = None,
) -> Optional[PanelObservation]:
    """The panel (``width`` wide) in one scan, or None when no run qualifies (never a silent
    zero). ``predicted`` is where the panel's face centre is expected, in the laser frame."""
    ranges = np.asarray(ranges, float)
    best, best_score = None, np.inf
    for run in _runs(ranges, cfg):
        found = _candidate(ranges, angles, run, width, cfg)
        if found is None:
            continue
        score = found.score
        if predicted is not None:
            miss = float(np.linalg.norm(found.centre - predicted))
            if miss > cfg.gate:
                continue
            score += 5.0 * miss / cfg.gate
        else:
            score += abs(np.arctan2(found.centre[1], found.centre[0]))  # the follower faces the robot ahead
        if score < best_score:
            best_score = score
            best = found.observation
    if best is None:
        log.debug("no panel in scan")
    return best


@dataclass
class _Candidate:
    observation: PanelObservation
    centre: np.ndarray
    score: float  # lower is better: how far its width and straightness are from the panel's


def _candidate(
    ranges: np.ndarray, angles: np.ndarray, run: np.ndarray, width: float, cfg: PanelDetectorConfig
) -> Optional[_Candidate]:
    """A run of beams as the panel, if it is straight and as wide (or covered at an edge)."""
    a, b = int(run[0]), int(run[-1]) + 1
    pts = np.column_stack([ranges[run] * np.cos(angles[run]), ranges[run] * np.sin(angles[run])])
    centroid, direction, rms = fit_line(pts)
    if rms > cfg.max_rms:
        return None
    # Beams sample an oblique face unevenly, so the face is measured from its ends, each
    # pushed out by half the local beam spacing, not from the centroid.
    if (pts[-1] - pts[0]) @ direction < 0:
        direction = -direction  # from the first (right) beam toward the last (left)
    proj = (pts - centroid) @ direction
    lo = proj[0] - 0.5 * abs(proj[1] - proj[0])
    hi = proj[-1] + 0.5 * abs(proj[-1] - proj[-2])
    seen = float(hi - lo)
    left_near = _side_is_nearer(ranges, b, ranges[b - 1], cfg)
    right_near = _side_is_nearer(ranges, a - 1, ranges[a], cfg)
    occluded = left_near or right_near
    too_wide = seen > width + cfg.width_tolerance
    if too_wide or (seen < width - cfg.width_tolerance and not occluded):
        return None
    if occluded and seen < 0.3 * width:
        return None
    normal = np.array([direction[1], -direction[0]])
    if normal @ centroid < 0:
        normal = -normal
    centre = _centre(centroid, direction, lo, hi, width, cfg.width_tolerance, left_near, right_near)
    score = abs(seen - width) / cfg.width_tolerance + rms / cfg.max_rms
    observation = PanelObservation(ranges[run].copy(), angles[run].copy(), pts, centre, normal, seen, rms, occluded)
    return _Candidate(observation, centre, score)


def _centre(centroid, direction, lo, hi, width, tolerance, left_near, right_near) -> np.ndarray:
    """The face centre: mid-way between the ends, or, with one edge covered by something
    nearer, half a panel width from the edge that is the panel's own."""
    cut = hi - lo < width - 0.25 * tolerance
    if cut and left_near and not right_near:
        return centroid + (lo + width / 2) * direction
    if cut and right_near and not left_near:
        return centroid + (hi - width / 2) * direction
    return centroid + 0.5 * (lo + hi) * direction
