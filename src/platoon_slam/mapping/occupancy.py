"""Occupancy from the map: voxels a beam crossed are free, voxels holding map points occupied,
the rest unknown; and the floor plan a ground robot navigates by (a ROS map_server grid).

Which scan saw a map point is not kept once the map is voxel-merged, so each point's beam is
traced from the nearest scan positions (as the mesh does, mapping/mesh.py): in a tube the
nearest scans are the ones that saw it, give or take a wall's thickness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import PlatoonSlamError

MAX_VOXELS = 100_000_000  # 100 MB a boolean grid: a long tube gets a coarser one, never runs out


@dataclass
class VoxelGrid:
    lo: np.ndarray  # the corner of voxel (0, 0, 0) (m)
    voxel: float  # edge (m)
    free: np.ndarray  # (X, Y, Z) bool: a beam crossed it
    occupied: np.ndarray  # (X, Y, Z) bool: a map point is in it

    def centres(self, mask: np.ndarray) -> np.ndarray:
        return self.lo + (np.argwhere(mask) + 0.5) * self.voxel


def grid_for(
    points: np.ndarray, margin: float, voxel: float, max_voxels: int = MAX_VOXELS
) -> tuple[np.ndarray, tuple[int, ...], float]:
    """(corner, shape, voxel) of a grid around ``points`` (2D or 3D); the voxel grows until it fits ``max_voxels``."""
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    shape = np.ceil((hi - lo) / voxel).astype(int) + 1
    while np.prod(shape.astype(float)) > max_voxels:
        voxel *= 1.25
        shape = np.ceil((hi - lo) / voxel).astype(int) + 1
    return lo, tuple(int(s) for s in shape), voxel


def carve(
    carved: np.ndarray, origin: np.ndarray, target: np.ndarray, short: float, lo: np.ndarray, voxel: float
) -> None:
    """Mark the voxels along each beam origin -> target, stopping ``short`` of the target."""
    ray = target - origin
    length = np.linalg.norm(ray, axis=1)
    reach = length - short
    step = voxel / 2
    for t in np.arange(0.0, float(reach.max(initial=0.0)), step):
        live = reach > t
        if not live.any():
            break
        at = origin[live] + ray[live] * (t / length[live])[:, None]
        carved[tuple(((at - lo) / voxel).astype(int).T)] = True


def carve_beams(
    carved: np.ndarray, cloud: np.ndarray, sensors: np.ndarray, lo: np.ndarray, voxel: float, beams_per_point: int = 2
) -> None:
    """Free the voxels along the beam from each of the ``beams_per_point`` nearest sensor
    positions to every map point, short of the point by half a voxel."""
    nearest = cKDTree(sensors).query(cloud, k=min(beams_per_point, len(sensors)))[1].reshape(len(cloud), -1)
    for k in range(nearest.shape[1]):
        origin = sensors[nearest[:, k]]
        for chunk in range(0, len(cloud), 200_000):
            carve(carved, origin[chunk : chunk + 200_000], cloud[chunk : chunk + 200_000], voxel / 2, lo, voxel)


def voxel_occupancy(cloud: np.ndarray, sensors: np.ndarray, voxel: float = 0.1) -> VoxelGrid:
    """Free, occupied and (neither) unknown voxels of the mapped space."""
    if len(cloud) == 0 or len(sensors) == 0:
        raise PlatoonSlamError(
            f"an occupancy map needs a map ({len(cloud)} points) and scan positions ({len(sensors)})"
        )
    lo, shape, voxel = grid_for(np.vstack([cloud, sensors]), 2 * voxel, voxel)
    lo = np.floor(lo / voxel) * voxel  # voxels on multiples of their size, as OctoMap's are
    shape = tuple(s + 1 for s in shape)
    free = np.zeros(shape, bool)
    carve_beams(free, cloud, sensors, lo, voxel)
    occupied = np.zeros(shape, bool)
    occupied[tuple(((cloud - lo) / voxel).astype(int).T)] = True
    free &= ~occupied
    return VoxelGrid(lo, voxel, free, occupied)


def plane_plan(cloud: np.ndarray, sensors: np.ndarray, cell: float = 0.1) -> tuple[np.ndarray, np.ndarray, float]:
    """A 2D map's occupancy grid (values as ``floor_plan``'s; row 0 at the lowest y), its
    origin (x, y) and its cell: the occupancy of the plane, its beams traced in 2D."""
    grid = voxel_occupancy(cloud[:, :2], sensors[:, :2], cell)
    plan = np.full(grid.free.shape, -1, np.int8)
    plan[grid.free], plan[grid.occupied] = 0, 100
    return plan.T, grid.lo, grid.voxel


def floor_plan(
    grid: VoxelGrid, path: np.ndarray, band: tuple[float, float] = (0.15, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
    """A 2D occupancy grid (values 100 occupied, 0 free, -1 unknown; row 0 at the lowest y) and
    its origin (x, y): a cell is occupied where a map point lies ``band`` above the floor (the
    robot's base height at the nearest ``path`` point: a sloping tube keeps its walls), free
    where only beams crossed that band."""
    X, Y, Z = grid.occupied.shape
    z = grid.lo[2] + (np.arange(Z) + 0.5) * grid.voxel
    tree = cKDTree(path[:, :2])
    plan = np.full((X, Y), -1, np.int8)
    for a in range(0, X, 64):  # slabs along x: the band mask of a whole 1 km grid would not fit
        b = min(a + 64, X)
        xy = grid.lo[:2] + (np.stack(np.meshgrid(np.arange(a, b), np.arange(Y), indexing="ij"), -1) + 0.5) * grid.voxel
        floor = path[tree.query(xy.reshape(-1, 2))[1], 2].reshape(b - a, Y)
        above = z[None, None, :] - floor[:, :, None]
        in_band = (above >= band[0]) & (above <= band[1])
        occupied = (grid.occupied[a:b] & in_band).any(axis=2)
        free = (grid.free[a:b] & in_band).any(axis=2) & ~occupied
        plan[a:b][free], plan[a:b][occupied] = 0, 100
    return plan.T, grid.lo[:2].copy()  # rows along y
