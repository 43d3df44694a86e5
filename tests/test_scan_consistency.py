"""Revisit consistency of a 2D map: the pairs a path's returns make, and the share of a scan's
points that land on the earlier pass, against geometry worked out by hand."""

import numpy as np

from platoon_slam.mapping.scan_consistency import consistency, revisit_pairs
from platoon_slam.geometry import se2


def _room_scan(pose: np.ndarray) -> np.ndarray:
    """Points every 1 cm on two walls of a corner (x = 3, y = 2 in the world), seen from ``pose``."""
    t = np.arange(-2.0, 2.0, 0.01)
    walls = np.vstack([np.c_[np.full_like(t, 3.0), t], np.c_[t + 1.0, np.full_like(t, 2.0)]])
    return se2.transform_points(se2.inverse(pose), walls)


def test_pairs_are_the_returns_far_enough_apart_in_time_and_near_in_pose():
    # out along x for 10 s, then back: the scans at x ≈ 0 meet again at t = 20 s, those at x = 1 at 18 s
    xs = np.r_[np.arange(0.0, 10.0), np.arange(10.0, -1.0, -1.0)]
    headings = np.r_[np.zeros(10), np.full(11, np.pi)]
    poses = np.array([se2.from_xytheta(x, 0.0, h) for x, h in zip(xs, headings)])
    stamps = np.arange(len(xs), dtype=float)
    # heading within 60 degrees: facing apart, no pairs at all
    assert revisit_pairs(poses, stamps, apart_s=5.0, near_m=0.5) == []
    same_way = np.array([se2.from_xytheta(x, 0.0, 0.0) for x in xs])
    pairs = revisit_pairs(same_way, stamps, apart_s=5.0, near_m=0.5)
    # scan 10 + m is at x = 10 - m, the same place as scan 10 - m, 2 m seconds later (≥ 5 s from m = 3)
    assert pairs == [(10 - m, 10 + m) for m in range(3, 11)]


def test_a_pass_placed_right_lands_on_the_earlier_one_and_a_shifted_one_does_not():
    first, again = se2.from_xytheta(0.0, 0.0, 0.0), se2.from_xytheta(0.3, -0.2, 0.4)
    scans = [_room_scan(first), _room_scan(again)]
    right = np.array([first, again])
    assert consistency(scans, right, [(0, 1)], gate_m=0.02) == 1.0
    # 10 cm off in both axes: no point of either wall within 5 cm of the earlier pass
    off = np.array([first, se2.from_xytheta(0.4, -0.1, 0.4)])
    assert consistency(scans, off, [(0, 1)], gate_m=0.05) == 0.0
    # 3 cm along x: the wall at x = 3 is missed at a 2 cm gate, the wall at y = 2 (sliding along itself) is not
    along = np.array([first, se2.from_xytheta(0.33, -0.2, 0.4)])
    assert abs(consistency(scans, along, [(0, 1)], gate_m=0.02) - 0.5) < 0.02
    assert consistency(scans, right, []) == 0.0
