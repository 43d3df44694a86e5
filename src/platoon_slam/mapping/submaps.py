"""Submaps of a 2D scan chain: runs of consecutive scans placed by the (locally good)
registration chain, each in the frame of its first scan, its anchor. A new submap starts every
half submap, so every scan but the first half-submap's lies in two and a later scan that
revisits a place finds one that covers it whole. Once its last scan is in, a submap is finished
and fixed: its grid (mapping/likelihood_grid.py) and its points for ICP are made from it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import se2
from .likelihood_grid import LikelihoodGrid, build
from .point_map import voxel_downsample


@dataclass(frozen=True)
class Submap:
    index: int
    nodes: tuple  # its scans' indices, the first its anchor
    poses: np.ndarray  # (K, 3, 3) each scan in the anchor's frame, from the chain
    centre: np.ndarray  # (2,) the middle of its scans' positions, anchor frame
    radius: float  # its scans' positions lie within this of the centre (m)

    @property
    def anchor(self) -> int:
        return self.nodes[0]

    def grid(self, scans: list[np.ndarray], resolution: float, sigma: float, levels: int) -> LikelihoodGrid:
        return build([scans[k] for k in self.nodes], self.poses, resolution, sigma, levels)

    def agreement(self, scans: list[np.ndarray], cell: float) -> np.ndarray:
        """(K,) the share of each member's points in a ``cell`` that another member's points fall in or
        next to: a scan the chain misplaced (turned by a step the wheels alone placed, in a turn) agrees
        with the rest far less than its neighbours do (freiburg-campus: 0.27-0.52 against 0.83-0.95)."""
        near = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)])
        own, covered = [], []
        for T, k in zip(self.poses, self.nodes):
            cells = np.floor(se2.transform_points(T, scans[k]) / cell).astype(np.int64)
            own.append(_keys(cells))
            covered.append(np.unique(_keys((cells[:, None, :] + near).reshape(-1, 2))))
        keys, members = np.unique(np.concatenate(covered), return_counts=True)
        shares = []
        for mine in own:
            at = np.clip(np.searchsorted(keys, mine), 0, len(keys) - 1)
            shares.append(float(np.mean(members[at] >= 2)) if len(mine) else 0.0)  # itself and another
        return np.array(shares)

    def nearest_agreeing(self, at: np.ndarray, agreement: np.ndarray, fraction: float) -> int:
        """The member nearest ``at`` (anchor frame) among those whose ``agreement`` reaches
        ``fraction`` of the best's."""
        distance = np.linalg.norm(self.poses[:, :2, 2] - at, axis=1)
        distance[agreement < fraction * agreement.max()] = np.inf
        return int(np.argmin(distance))

    def points(self, scans: list[np.ndarray], voxel: float) -> np.ndarray:
        """Its scans' points in the anchor's frame, one per ``voxel``: the target ICP refines on."""
        every = np.vstack([se2.transform_points(T, scans[k]) for T, k in zip(self.poses, self.nodes)])
        return voxel_downsample(every, voxel)


def _keys(cells: np.ndarray) -> np.ndarray:
    """One int64 per (i, j) cell (|i|, |j| < 2^31)."""
    return (cells[:, 0] << 32) + (cells[:, 1] & 0xFFFFFFFF)


def finished_by(node: int, size: int) -> int | None:
    """The index of the submap that ``node`` completes, if any: submap s holds the scans
    s * size/2 to s * size/2 + size - 1."""
    step = max(1, size // 2)
    start = node - size + 1
    return start // step if start >= 0 and start % step == 0 else None


def make(index: int, size: int, chain: list[np.ndarray]) -> Submap:
    """Submap ``index`` from the chain's poses (SE(2), one per scan, in the chain's frame)."""
    start = index * max(1, size // 2)
    nodes = tuple(range(start, start + size))
    to_anchor = se2.inverse(chain[start])
    poses = np.array([to_anchor @ chain[k] for k in nodes])
    positions = poses[:, :2, 2]
    centre = 0.5 * (positions.min(axis=0) + positions.max(axis=0))
    radius = float(np.linalg.norm(positions - centre, axis=1).max())
    return Submap(index, nodes, poses, centre, radius)
