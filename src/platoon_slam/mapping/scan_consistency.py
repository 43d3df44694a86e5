"""How well a 2D map holds together where the path returns, without ground truth: for pairs of
scans taken far apart in time from nearly the same pose, the share of the later scan's points
that land within a gate of the earlier scan's, both placed by the poses being judged. The same
pairs score every pose set, so a log's reference solution and a mapper's can be compared on it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import se2

GATE_M = 0.1  # two passes of a wall placed right lie within this (a URG-04LX's ranges: ~3 cm)
APART_S, NEAR_M, NEAR_DEG = 30.0, 1.0, 60.0  # a revisit: this long after, this near in position and heading


def revisit_pairs(
    poses: np.ndarray,
    stamps_s: np.ndarray,
    apart_s: float = APART_S,
    near_m: float = NEAR_M,
    near_deg: float = NEAR_DEG,
) -> list[tuple[int, int]]:
    """(earlier, later) for every two scans at least ``apart_s`` seconds apart whose ``poses``
    (N,3,3) are within ``near_m`` and ``near_deg`` of each other."""
    heading = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
    pairs = []
    for k in range(len(poses)):
        earlier = np.nonzero(stamps_s <= stamps_s[k] - apart_s)[0]
        near = np.linalg.norm(poses[earlier, :2, 2] - poses[k, :2, 2], axis=1) < near_m
        turn = np.degrees(np.abs(np.angle(np.exp(1j * (heading[earlier] - heading[k])))))
        pairs += [(int(j), k) for j in earlier[near & (turn < near_deg)]]
    return pairs


def consistency(scans: list, poses: np.ndarray, pairs: list[tuple[int, int]], gate_m: float = GATE_M) -> float:
    """The share of the later scans' points within ``gate_m`` of their earlier scan's points, each
    scan (robot-frame (n,2) points) placed by ``poses``; 0 without pairs."""
    trees: dict[int, cKDTree] = {}
    matched = total = 0
    for j, k in pairs:
        later = se2.transform_points(se2.inverse(poses[j]) @ poses[k], scans[k])
        tree = trees.setdefault(j, cKDTree(scans[j]))
        d, _ = tree.query(later, distance_upper_bound=gate_m)
        matched, total = matched + int(np.isfinite(d).sum()), total + len(d)
    return matched / max(total, 1)
