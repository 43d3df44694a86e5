"""A surface mesh of a tube from its map, and the tube's cross-section profile along its length.

The mesh: the tube's inside is the space the laser beams crossed. Each map point is joined to
the sensors of the ``beams_per_point`` scan positions nearest to it (the map merges scans, so
which scans saw a point is not stored; the nearest ones did, except round a sharp corner; one
is not enough, since a laser is blind behind itself, over its own robot) and the voxels along
those beams, up to the point's own voxel, are free. A morphological closing with a ball of radius
``close`` fills the wedges between neighbouring beams (scan lines are 35 cm apart at 4 m)
without moving the boundary off the points (a dilation alone would push it through the wall
wherever the beams graze it); marching cubes on the (lightly smoothed) indicator gives the
surface. Space no beam crossed stays solid, so a hole in the map cannot flood the
inside: the mesh is closed (watertight), with caps where the map ends; `supported` tells
which vertices lie on mapped surface. A 2D map (a single robot's log) has no heights: its free
space is carved in the plane and raised to walls of a given height (`extruded_mesh`).
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import PlatoonSlamError
from ..geometry.polyline import resample_polyline
from .occupancy import carve_beams, grid_for

log = logging.getLogger(__name__)
MAX_VOXELS = 60_000_000  # ~60 MB per boolean grid; a coarser voxel beyond it
SNAP = 0.01  # of the indicator's 0..1 range: grid values this near the surface's level are moved off it


def _ball(radius_voxels: float, dims: int = 3) -> np.ndarray:
    r = int(np.ceil(radius_voxels))
    g = np.mgrid[(slice(-r, r + 1),) * dims]
    return (g**2).sum(axis=0) <= radius_voxels**2


def tube_mesh(
    cloud: np.ndarray,
    sensors: np.ndarray,
    robots: np.ndarray = np.zeros((0, 3)),
    body: tuple[float, float] = (0.35, 0.45),
    voxel: float = 0.08,
    close: float = 0.16,
    beams_per_point: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), triangles (F, 3)) of the tube's surface from its map ``cloud``, the
    laser's position at every scan (``sensors``, (N, 3)) and where the robots stood
    (``robots``, their base on the floor): the space their bodies filled (``body``: half
    width, height) is inside too, though no beam crossed it."""
    if len(cloud) < 100 or len(sensors) < 1:
        raise PlatoonSlamError(f"a mesh needs a map ({len(cloud)} points) and scan positions ({len(sensors)})")
    close = max(close, 2 * voxel)  # a closing under two voxels fills no wedge
    lo, shape, coarse = grid_for(np.vstack([cloud, sensors]), 3 * voxel + close, voxel, MAX_VOXELS)
    if coarse > voxel:
        log.warning("mesh voxel coarsened to %.2f m to fit a %s grid", coarse, "x".join(map(str, shape)))
    voxel = coarse
    carved = np.zeros(shape, bool)
    carve_beams(carved, cloud, sensors, lo, voxel, beams_per_point)
    half, height = body
    for base in robots:  # axis-aligned boxes: a little generous when the robot stands askew
        a = np.maximum(((base - [half, half, -voxel] - lo) / voxel).astype(int), 0)
        b = ((base + [half, half, height] - lo) / voxel).astype(int) + 1
        carved[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = True
    return _surface(ndimage.binary_closing(carved, structure=_ball(close / voxel)), lo, voxel)


def extruded_mesh(
    cloud: np.ndarray, sensors: np.ndarray, height: float, voxel: float = 0.08, close: float = 0.16
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a 2D map's free space (its ``cloud`` on the plane, scanned from
    ``sensors``) raised to walls ``height`` high: the floor plan as a closed 2.5D model. The
    free space is carved and closed as the tube's is, in the plane."""
    if len(cloud) < 100 or len(sensors) < 1:
        raise PlatoonSlamError(f"a mesh needs a map ({len(cloud)} points) and scan positions ({len(sensors)})")
    close = max(close, 2 * voxel)
    flat = np.vstack([cloud[:, :2], sensors[:, :2]])
    lo, shape, coarse = grid_for(flat, 3 * voxel + close, voxel, MAX_VOXELS // max(int(height / voxel) + 1, 1))
    if coarse > voxel:
        log.warning("mesh voxel coarsened to %.2f m to fit a %s grid", coarse, "x".join(map(str, shape)))
    carved = np.zeros(shape, bool)
    carve_beams(carved, cloud[:, :2], sensors[:, :2], lo, coarse)
    free = ndimage.binary_closing(carved, structure=_ball(close / coarse, dims=2))
    layers = max(int(round(height / coarse)), 1)
    return _surface(np.repeat(free[:, :, None], layers, axis=2), np.array([*lo, 0.0]), coarse)


def _surface(inside: np.ndarray, lo: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """The closed surface round the ``inside`` voxels of a grid whose voxel (0, 0, 0) starts at
    ``lo``: the largest piece, normals pointing out of the inside."""
    # Zeros all round, so the surface closes even where the inside reaches the grid's edge.
    field = np.pad(ndimage.gaussian_filter(inside.astype(np.float32), sigma=0.8), 1)
    # A grid value at (or next to) the level puts a vertex on a grid corner, where the
    # triangles of neighbouring cells meet as slivers that cross each other (Open3D found 5
    # pairs in a 32 m tube's mesh that trimesh calls watertight). Values within SNAP of the
    # level are pushed to SNAP from it: vertices move by well under a millimetre at 8 cm voxels.
    near = np.abs(field - 0.5) < SNAP
    field[near] = np.where(field[near] >= 0.5, 0.5 + SNAP, 0.5 - SNAP)
    from skimage.measure import marching_cubes

    vertices, faces, _, _ = marching_cubes(field, level=0.5)
    # Index i is the voxel [lo + i voxel, lo + (i + 1) voxel) (the pad adds one): its centre.
    vertices, faces = lo + (vertices - 0.5) * voxel, faces[:, ::-1].astype(np.int64)  # normals out of the tube
    # The tube is the largest piece. Others: a solid speck the smoothing cut off a thin link,
    # or a little space freed beyond a thin wall by a beam joined to the wrong scan.
    pieces = trimesh.Trimesh(vertices, faces, process=False).split(only_watertight=False)
    tube = max(pieces, key=lambda piece: len(piece.faces))
    return np.asarray(tube.vertices), np.asarray(tube.faces, dtype=np.int64)


def supported(vertices: np.ndarray, cloud: np.ndarray, distance: float = 0.25) -> np.ndarray:
    """Which mesh vertices lie on mapped surface (within ``distance`` of a map point); the
    others are caps where the map ends."""
    return cKDTree(cloud).query(vertices, distance_upper_bound=distance)[0] < distance


def cross_sections(vertices: np.ndarray, faces: np.ndarray, path: np.ndarray, spacing: float = 0.5) -> np.ndarray:
    """The tube's width and height along ``path``: rows (distance along the path, width,
    height) every ``spacing`` metres, from the mesh's section by the vertical plane across the
    path there: the loop of the section around the path point (the largest, where rocks give
    small ones inside it); width is its extent across the path, height floor to ceiling on
    the vertical through the path point. NaN where no loop surrounds the path point."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    dense = resample_polyline(path, 0.05)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    rows = []
    for at in np.arange(0.0, s[-1] + 1e-9, spacing):
        k = min(int(np.searchsorted(s, at)), len(dense) - 1)
        a, b = dense[max(k - 4, 0)], dense[min(k + 4, len(dense) - 1)]
        tangent = np.array([*(b - a)[:2], 0.0])
        tangent /= max(np.linalg.norm(tangent), 1e-9)
        across_axis = np.array([-tangent[1], tangent[0], 0.0])
        loop = _surrounding_loop(mesh.section(plane_origin=dense[k], plane_normal=tangent), dense[k], across_axis)
        if loop is None:
            rows.append((at, np.nan, np.nan))
            continue
        u, z = loop[:, 0], loop[:, 1]
        a, b = np.arange(len(u)), np.roll(np.arange(len(u)), -1)
        cut = (u[a] > 0) != (u[b] > 0)  # edges across the vertical through the path point
        z_cut = z[a[cut]] + (0.0 - u[a[cut]]) * (z[b[cut]] - z[a[cut]]) / (u[b[cut]] - u[a[cut]])
        rows.append((at, float(u.max() - u.min()), float(z_cut.max() - z_cut.min())))
    return np.array(rows)


def _surrounding_loop(section, origin: np.ndarray, across_axis: np.ndarray) -> "np.ndarray | None":
    """(across, up) coordinates of the largest closed loop of a section that surrounds ``origin``."""
    if section is None:
        return None
    best, best_area = None, 0.0
    for loop in section.discrete:
        uv = np.column_stack([(loop - origin) @ across_axis, loop[:, 2] - origin[2]])
        if len(uv) < 4 or not _contains(uv, (0.0, 0.0)):
            continue
        area = 0.5 * abs(np.dot(uv[:, 0], np.roll(uv[:, 1], 1)) - np.dot(uv[:, 1], np.roll(uv[:, 0], 1)))
        if area > best_area:
            best, best_area = uv, area
    return best


def _contains(polygon: np.ndarray, point) -> bool:
    """Even-odd rule: a ray from ``point`` along +u crosses the polygon's edges an odd number of times."""
    x, y = point
    a, b = polygon, np.roll(polygon, -1, axis=0)
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (at > x)) % 2)
