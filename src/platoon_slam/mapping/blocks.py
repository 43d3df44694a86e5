"""The graph's map in blocks: every few consecutive lead sweeps merged into one voxel cloud in
the frame of the block's first lead pose, so memory grows with the surface mapped, not with
the sweeps taken (consecutive sweeps overlap by most of their points). After optimisation each
block is placed at its first cycle's optimised pose; loop closures register block to block.
The horizontal slices that loop closures register first are merged the same way, in the
anchor's heading frame (its position and heading, levelled).

Inside a block the sweeps keep the relative poses they had when it closed: the 3D
registration's step where it was used, else the platoon estimate's (a block spans a few
metres, over which the two differ by millimetres to centimetres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import se2, se3
from ..platoon.measurement import planar
from .point_map import PointMap, voxel_downsample

SLICE_VOXEL = 0.02  # m: merged slices keep about the density of one (rays ~2 cm apart at 4 m)


@dataclass
class Block:
    anchor: int  # position (in the mapped cycles) of its first cycle
    members: list  # positions of its cycles, in order
    T_anchor_member: np.ndarray  # (K,4,4): each member's lead pose in the anchor's frame
    points: np.ndarray  # (N,3) float32 in the anchor's lead frame, voxelled
    T2_anchor_member: np.ndarray  # (K,3,3): each member's heading frame in the anchor's
    slice_points: np.ndarray  # (M,2) float32: the members' horizontal slices in the anchor's heading frame


@dataclass
class BlockMap:
    voxel: float
    size: int  # cycles per block
    blocks: list = field(default_factory=list)
    open: list = field(default_factory=list)  # the open block's (position, local cloud, slice)
    _of: dict = field(default_factory=dict)  # position -> its block's number

    def add(self, position: int, cloud: np.ndarray, slice_: np.ndarray) -> None:
        """One cycle's sweep, in its lead's base frame (voxelled), and its horizontal slice,
        (M,2) in its lead's heading frame."""
        self.open.append((position, cloud, slice_))

    def ready(self) -> bool:
        return len(self.open) >= self.size

    def close(self, estimates: list) -> None:
        """Merge the open cycles into a block; ``estimates`` are their CycleEstimates, whose
        registrations must be final by now."""
        if not self.open:
            return
        poses = [np.eye(4)]
        for before, e in zip(estimates, estimates[1:]):
            step = e.reg3d.T if e.reg3d_used else se3.inverse(_lead_pose(before)) @ _lead_pose(e)
            poses.append(poses[-1] @ step)
        points = np.vstack([se3.transform_points(P, cloud) for P, (_, cloud, _) in zip(poses, self.open)])
        # The members' heading frames seen from the anchor's, levelled by the anchor's tilt
        anchor = _lead_pose(estimates[0])
        tilt = se3.inverse(se3.heading_frame(anchor)) @ anchor
        headings = np.array([planar(tilt @ P) for P in poses])
        slices = np.vstack([se2.transform_points(H, slice_) for H, (_, _, slice_) in zip(headings, self.open)])
        members = [position for position, _, _ in self.open]
        self.blocks.append(Block(members[0], members, np.array(poses),
                                 voxel_downsample(points, self.voxel).astype(np.float32), headings,
                                 voxel_downsample(slices, SLICE_VOXEL).astype(np.float32)))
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
        """A cycle's block's horizontal slice, (M,2) in that cycle's heading frame; its own
        slice while the block is open."""
        if position not in self._of:
            return next(slice_ for p, _, slice_ in self.open if p == position).astype(np.float64)
        block = self.blocks[self._of[position]]
        H = se2.inverse(block.T2_anchor_member[block.members.index(position)])
        return se2.transform_points(H, block.slice_points.astype(np.float64))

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
    return estimate.T3_world_lead if estimate.T3_world_lead is not None else estimate.lifted()[0]

