"""The graph's initial values: the platoon chain, re-placed where a cycle was dead-reckoned and
a registration knows better."""

from __future__ import annotations

import numpy as np

from ..geometry import se3
from .estimate import CycleEstimate, CyclePoses


def place_online(estimate: CycleEstimate, placed: list) -> tuple[np.ndarray, np.ndarray]:
    """The SE(3) lead and follower poses a cycle enters iSAM2 with, after the ``placed`` cycles
    (their optimum): a dead-reckoned cycle starts where its registration puts it (see
    follow_registrations)."""
    lead, follower = estimate.lifted()
    estimate.poses.set3_behind(estimate.lifted_behind())
    measured, dead_reckoned = estimate.measured, estimate.faults.seed_dead_reckoned
    if dead_reckoned and measured.reg3d_used and measured.reg3d is not None and placed:
        return stepped(placed[-1].poses.T3_world_lead, measured.reg3d.T, lead, follower, estimate.poses)
    if dead_reckoned and measured.reg3d_skip is not None and len(placed) >= 2:
        return stepped(placed[-2].poses.T3_world_lead, measured.reg3d_skip.T, lead, follower, estimate.poses)
    return lead, follower


def stepped(
    before: np.ndarray, step: np.ndarray, lead: np.ndarray, follower: np.ndarray, poses: CyclePoses
) -> tuple[np.ndarray, np.ndarray]:
    """The lead placed ``step`` after the pose ``before``, and the follower moved with it
    (its pose relative to the lead kept), as are the followers behind it in ``poses``."""
    placed = before @ step
    moved = placed @ se3.inverse(lead)
    poses.set3_behind({name: moved @ T for name, T in poses.behind3.items()})
    return placed, moved @ follower


def follow_registrations(cycles: list[CycleEstimate]) -> None:
    """The graph's initial values: where a cycle's platoon estimate was dead-reckoned (no
    panel), the used 3D registration places it instead (or, without one, the registration to
    the sweep two back), and every later cycle moves with it.
    From a dead-reckoned start metres off (wheels spinning in a slip burst) the graph's robust
    kernel would let the right registration go and keep the wrong step (a 200 m tube with
    faults ended 23 m off, its registrations all within 3 cm of the truth; a hallway's step
    after a left-out sweep kept 0.8 m of wheel slip, its registration past it within 1 cm)."""
    # Re-chained step by step (never a product of corrections, whose rounding compounds).
    placed = was = cycles[0].poses.pair3()[0]
    placed_before: np.ndarray | None = None
    moved = False  # nothing to change until the first such cycle
    for c in cycles[1:]:
        old_lead, old_follower = c.poses.pair3()
        measured, dead_reckoned = c.measured, c.faults.seed_dead_reckoned
        if dead_reckoned and measured.reg3d_used and measured.reg3d is not None:
            step, moved = measured.reg3d.T, True
        elif dead_reckoned and measured.reg3d_skip is not None and placed_before is not None:
            step, moved = se3.inverse(placed) @ placed_before @ measured.reg3d_skip.T, True
        else:
            step = se3.inverse(was) @ old_lead
        if moved:
            c.poses.set3(*stepped(placed, step, old_lead, old_follower, c.poses))
        placed_before, placed, was = placed, c.poses.pair3()[0], old_lead
