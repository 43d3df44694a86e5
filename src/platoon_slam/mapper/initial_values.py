"""The graph's initial values: the platoon chain, re-placed where a cycle was dead-reckoned and
a registration knows better."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry import se3
from .estimate import CycleEstimate


def place_online(estimate: CycleEstimate, placed: list) -> tuple[np.ndarray, np.ndarray]:
    """The SE(3) lead and follower poses a cycle enters iSAM2 with, after the ``placed`` cycles
    (their optimum): a dead-reckoned cycle starts where its registration puts it (see
    follow_registrations)."""
    lead, follower = estimate.lifted()
    if estimate.seed_dead_reckoned and estimate.reg3d_used and estimate.reg3d is not None and placed:
        lead, follower = stepped(placed[-1].T3_world_lead, estimate.reg3d.T, lead, follower)
    elif estimate.seed_dead_reckoned and estimate.reg3d_skip is not None and len(placed) >= 2:
        lead, follower = stepped(placed[-2].T3_world_lead, estimate.reg3d_skip.T, lead, follower)
    return lead, follower


def stepped(before: Any, step: np.ndarray, lead: Any, follower: Any) -> tuple:
    """The lead placed ``step`` after the pose ``before``, and the follower moved with it
    (its pose relative to the lead kept)."""
    placed = before @ step
    return placed, placed @ se3.inverse(lead) @ follower


def follow_registrations(cycles: list[Any]) -> None:
    """The graph's initial values: where a cycle's platoon estimate was dead-reckoned (no
    panel), the used 3D registration places it instead (or, without one, the registration to
    the sweep two back), and every later cycle moves with it.
    From a dead-reckoned start metres off (wheels spinning in a slip burst) the graph's robust
    kernel would let the right registration go and keep the wrong step (a 200 m tube with
    faults ended 23 m off, its registrations all within 3 cm of the truth; a hallway's step
    after a left-out sweep kept 0.8 m of wheel slip, its registration past it within 1 cm)."""
    # Re-chained step by step (never a product of corrections, whose rounding compounds).
    placed, was, placed_before = cycles[0].T3_world_lead, cycles[0].T3_world_lead, None
    moved = False  # nothing to change until the first such cycle
    for c in cycles[1:]:
        old_lead = c.T3_world_lead
        if c.seed_dead_reckoned and c.reg3d_used and c.reg3d is not None:
            step, moved = c.reg3d.T, True
        elif c.seed_dead_reckoned and c.reg3d_skip is not None and placed_before is not None:
            step, moved = se3.inverse(placed) @ placed_before @ c.reg3d_skip.T, True
        else:
            step = se3.inverse(was) @ old_lead
        if moved:
            c.set_pose3(*stepped(placed, step, old_lead, c.T3_world_follower))
        placed_before, placed, was = placed, c.T3_world_lead, old_lead
