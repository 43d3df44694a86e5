"""The graph's map in blocks: every few consecutive lead sweeps merged into one voxel cloud in
the frame of the block's first lead pose, so memory grows with the surface mapped, not with
the sweeps taken (consecutive sweeps overlap by most of their points). After optimisation each
block is placed at its first cycle's optimised pose; loop closures register block to block.
Each member's horizontal slice (which loop closures register first) is kept too, thinned to
one point per 2 cm cell in its own heading frame, but not merged: along a corridor the 3D
registration's steps are centimetres off on the axis, and slices merged at those steps blurred
the door frames that fix a closure there (a simulated hallway's closure 2.6 cm off and refused
on its RMSE); aligning them to the anchor's by ICP failed where a member's match slid (8 cm
RMSE at the hallway's last corner). A thinned slice is a tenth of a whole one (3–4.5 kB).

Inside a block the sweeps keep the relative poses they had when it closed: the 3D
registration's step where it was used, else the platoon estimate's (a block spans a few
metres, over which the two differ by millimetres to centimetres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import se3
from .point_map import PointMap, voxel_downsample

# m: a slice holds several near-level scan lines hitting the same wall (~4,400 returns on the
# hallway); one per 2 cm cell (~420) keeps its shape (ICP's RMSE to it 3.7 mm, to the whole 4.0)
SLICE_VOXEL = 0.02


@dataclass
class Block:
    anchor: int  # position (in the mapped cycles) of its first cycle
    members: list  # positions of its cycles, in order
    T_anchor_member: np.ndarray  # (K,4,4): each member's lead pose in the anchor's frame
    points: np.ndarray  # (N,3) float32 in the anchor's lead frame, voxelled
    slices: list  # each member's horizontal slice, (M,2) float32 in its heading frame, thinned


@dataclass
class BlockMap:
    voxel: float
    size: int  # cycles per block
    blocks: list = field(default_factory=list)
    open: list = field(default_factory=list)  # the open block's (position, local cloud, slice)
    _of: dict = field(default_factory=dict)  # position -> its block's number

    def add(self, position: int, cloud: np.ndarray, slice_: np.ndarray) -> None:
        """One cycle's sweep, in its lead's base frame (voxelled), and its horizontal slice,
        (M,2) in its lead's heading frame (thinned here)."""
        self.open.append((position, cloud, voxel_downsample(slice_, SLICE_VOXEL).astype(np.float32)))

    def ready(self) -> bool:
        return len(self.open) >= self.size

    def close(self, estimates: list) -> None:
        """Merge the open cycles into a block; ``estimates`` are their CycleEstimates, whose
        registrations must be final by now."""
        if not self.open:
            return
        poses = [np.eye(4)]
        for before, e in zip(estimates, estimates[1:]):
            step = e.measured.reg3d.T if e.measured.reg3d_used else se3.inverse(_lead_pose(before)) @ _lead_pose(e)
            poses.append(poses[-1] @ step)
        points = np.vstack([se3.transform_points(P, cloud) for P, (_, cloud, _) in zip(poses, self.open)])
        members = [position for position, _, _ in self.open]
        self.blocks.append(
            Block(
                members[0],
                members,
                np.array(poses),
                voxel_downsample(points, self.voxel).astype(np.float32),
                [slice_ for _, _, slice_ in self.open],
            )
        )
        for position in members:
            self._of[position] = len(self.blocks) - 1
        self.open = []

    def cloud_in(self, position: int) -> np.ndarray:
        """A cycle's block, in that cycle's lead frame; its own sweep while the block is open."""
        if position not in self._of:
            return next(cloud for p, cloud, _ in self.open if p == position)
        block = self.blocks[self._of[position]]
        T = se3.inverse(block.T_anchor_member[block.members.index(position)])
        return se3.transform_points(T, block.points.astype(np.float64))

    def slice_in(self, position: int) -> np.ndarray:
        """A cycle's horizontal slice (thinned), (M,2) in its heading frame."""
        if position not in self._of:
            return next(slice_ for p, _, slice_ in self.open if p == position).astype(np.float64)
        block = self.blocks[self._of[position]]
        return block.slices[block.members.index(position)].astype(np.float64)

    def map(self, T_world_lead) -> np.ndarray:
        """The map with each block at its first cycle's pose (``T_world_lead[position]``) and
        the open block's sweeps at theirs (those with a pose yet)."""
        point_map = PointMap(self.voxel)
        for block in self.blocks:
            point_map.add(se3.transform_points(T_world_lead[block.anchor], block.points.astype(np.float64)))
        for position, cloud, _ in self.open:
            if position < len(T_world_lead):
                point_map.add(se3.transform_points(T_world_lead[position], cloud))
        return point_map.points()

    def restore(self, blocks: list, open_: list) -> None:
        """As a checkpoint kept them: the closed blocks and the open block's sweeps."""
        self.blocks, self.open = list(blocks), list(open_)
        self._of = {position: k for k, block in enumerate(self.blocks) for position in block.members}


def _lead_pose(estimate) -> np.ndarray:
    return estimate.poses.T3_world_lead if estimate.poses.T3_world_lead is not None else estimate.lifted()[0]
