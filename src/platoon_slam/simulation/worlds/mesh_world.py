"""A user's mesh (PLY, OBJ, STL) as a world, with a path given or computed along free space.

Free space is found on a grid: rays cast up from below the mesh meet it at a column's
surfaces; the lowest gap between them with the room the robots need (their passage: height and
half width, from the platform) is a floor. Above the last surface is the sky only in a mesh
without a roof: over a cave's outer roof it is outside (whichever way the normals face). A floor
is grown from such a seed cell by cell where the step is not too steep and no wall stands
between; cells closer to a wall than the half width are dropped. Without a start, floors are
grown from the tallest seeds over the whole mesh first, and the one with the longest route wins.
The path runs between the two ends of the longest geodesic (a double Dijkstra sweep) through
that free space, with edge costs that keep it away from the walls.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import (
    distance_transform_edt,
    label,
    maximum_filter,
    uniform_filter1d,
)
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ...config import MeshWorld, PanelConfig, PlatformConfig, robot_passage
from ...errors import WorldError
from ..raycast import RayCaster
from ...geometry.polyline import resample_polyline
from .base import World

MAX_STEP_SLOPE = np.tan(np.radians(25.0))
SEED_COLUMNS = 4000  # columns sampled over the mesh for the floors' seeds
MAX_FLOORS = 24  # floors grown from seeds before the widest is taken


def load_mesh(path: Path, scale: float = 1.0) -> trimesh.Trimesh:
    path = Path(path)
    if not path.is_file():
        raise WorldError(f"{path}: mesh file not found")
    kind = path.suffix.lower()
    if kind not in (".ply", ".obj", ".stl", ".off", ".glb"):
        raise WorldError(f"{path}: expected a PLY, OBJ or STL mesh, got '{path.suffix}'")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for corrupt files
        raise WorldError(
            f"{path}: cannot read the mesh: not a valid {kind[1:].upper()} file, or cut short "
            f"({type(err).__name__}: {err})"
        ) from None
    _check_complete(path, mesh)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise WorldError(f"{path}: the file holds no triangles")
    mesh.process()  # merge duplicate vertices, as trimesh does by default
    if scale != 1.0:
        mesh.apply_scale(scale)
    return mesh


def _check_complete(path: Path, mesh) -> None:
    """A PLY or binary STL that holds fewer vertices or triangles than its header declares was cut
    short (trimesh reads a truncated ASCII PLY's remainder without a word)."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    if head.startswith(b"ply"):
        declared = dict(re.findall(rb"^element (\w+) (\d+)", head.split(b"end_header")[0], re.MULTILINE))
        counts = {b"vertex": len(getattr(mesh, "vertices", ())), b"face": len(getattr(mesh, "faces", ()))}
        for element, found in counts.items():
            if element in declared and found < int(declared[element]):
                raise WorldError(
                    f"{path}: the PLY header declares {int(declared[element])} {element.decode()} "
                    f"elements but the file holds {found}: it was cut short"
                )
    elif path.suffix.lower() == ".stl" and not head[:5].lower().startswith(b"solid") and len(head) >= 84:
        triangles = int.from_bytes(head[80:84], "little")
        size = path.stat().st_size
        if size < 84 + 50 * triangles:
            raise WorldError(
                f"{path}: the binary STL declares {triangles} triangles ({84 + 50 * triangles} bytes) "
                f"but the file has {size} bytes: it was cut short"
            )


def generate(cfg: MeshWorld, seed: int) -> World:
    if cfg.path is None:
        raise WorldError("world.path: a mesh world needs its mesh file (PLY, OBJ, STL)")
    mesh = load_mesh(cfg.path, cfg.scale)
    caster = RayCaster(mesh)
    passage = robot_passage(PlatformConfig(), PanelConfig())  # the default robots', unless the config says
    passage = (cfg.passage_height or passage[0], cfg.passage_half_width or passage[1])
    grid = _free_space_grid(mesh, caster, cfg.grid_resolution, passage, None if cfg.start is None else cfg.start[:2])
    if cfg.waypoints:
        start = np.array(cfg.start[:2]) if cfg.start else np.asarray(cfg.waypoints[0], float)
        xy = np.vstack([start, np.asarray(cfg.waypoints, float)])
        for k, (x, y) in enumerate(xy):
            if not grid.is_free(x, y):
                raise WorldError(f"world.waypoints[{max(k - 1, 0)}] ({x:.2f}, {y:.2f}) is not in free space")
        path = resample_polyline(xy, 0.05)
    else:
        path = grid.longest_path(None if cfg.start is None else cfg.start[:2])
    z = grid.floor_at(path)
    centreline = np.column_stack([path, z])
    spec = {"type": "mesh", "seed": seed, **cfg.model_dump(mode="json", exclude={"seed", "type"})}
    start_yaw = None if cfg.start is None else float(cfg.start[2])
    return World(f"mesh:{Path(cfg.path).name}", mesh, centreline, False, cfg.floor_material, spec, start_yaw=start_yaw)


class _FreeGrid:
    def __init__(self, origin, res, floor, free):
        self.origin, self.res, self.floor, self.free = origin, res, floor, free

    @classmethod
    def of(cls, xs, ys, res, floor, free) -> "_FreeGrid":
        return cls(np.array([xs[0], ys[0]]), res, np.where(np.isfinite(floor), floor, 0.0), free)

    def cell(self, x, y):
        return (int(round((x - self.origin[0]) / self.res)), int(round((y - self.origin[1]) / self.res)))

    def is_free(self, x, y) -> bool:
        i, j = self.cell(x, y)
        return 0 <= i < self.free.shape[0] and 0 <= j < self.free.shape[1] and bool(self.free[i, j])

    def floor_at(self, xy) -> np.ndarray:
        idx = np.array([self.cell(x, y) for x, y in xy])
        idx = np.clip(idx, 0, np.array(self.free.shape) - 1)
        return self.floor[idx[:, 0], idx[:, 1]]

    def longest_path(self, start_xy) -> np.ndarray:
        labels, count = label(self.free, structure=np.ones((3, 3)))
        if count == 0:
            raise WorldError("the mesh has no free space wide and high enough for the robots")
        if start_xy is not None:
            if not self.is_free(*start_xy):
                raise WorldError(
                    f"world.start ({start_xy[0]:.2f}, {start_xy[1]:.2f}) is too close to a wall or not drivable"
                )
            component = labels[self.cell(*start_xy)]
        else:
            component = np.argmax(np.bincount(labels.ravel())[1:]) + 1
        cells = np.argwhere(labels == component)
        graph, index, clearance = self._graph(cells)
        # Path ends lie on the medial ridge of the free space, not in its corners.
        ridge = clearance >= 0.9 * maximum_filter(clearance, size=max(3, int(round(1.0 / self.res))))
        on_ridge = ridge[cells[:, 0], cells[:, 1]]

        def farthest(source: int) -> tuple[int, np.ndarray]:
            dist, pred = dijkstra(graph, indices=source, return_predecessors=True)
            reach = np.where(np.isinf(dist) | ~on_ridge, -1.0, dist)
            return int(np.argmax(reach)), pred

        first = index[self.cell(*start_xy)] if start_xy is not None else int(np.argmax(on_ridge))
        a = first if start_xy is not None else farthest(first)[0]
        b, pred = farthest(a)
        chain = [b]
        while chain[-1] != a:
            chain.append(pred[chain[-1]])
        xy = self.origin + cells[chain[::-1]] * self.res
        if len(xy) < 3:
            raise WorldError("the free space is too small for a platoon path")
        xy = uniform_filter1d(xy, size=min(9, len(xy)), axis=0, mode="nearest")
        return resample_polyline(xy, 0.05)

    def _graph(self, cells):
        clearance = distance_transform_edt(self.free) * self.res
        index = {tuple(c): k for k, c in enumerate(cells)}
        rows, cols, weights = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            for k, (i, j) in enumerate(cells):
                other = index.get((i + di, j + dj))
                if other is not None:
                    step = self.res * np.hypot(di, dj)
                    c = min(clearance[i, j], clearance[i + di, j + dj])
                    rows.append(k)
                    cols.append(other)
                    weights.append(step * (1.0 + 1.0 / max(c, 1e-3)))
        n = len(cells)
        graph = coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
        return graph + graph.T, index, clearance


def _unit(n: int, direction) -> np.ndarray:
    return np.tile(np.asarray(direction, float), (n, 1))


def _column_hits(caster: RayCaster, xy: np.ndarray, z_below: float, max_hits: int = 32) -> list[list[float]]:
    """Heights, going up, where vertical rays from ``z_below`` at each of ``xy`` meet the mesh."""
    hits: list[list[float]] = [[] for _ in range(len(xy))]
    active = np.arange(len(xy))
    z = np.full(len(xy), float(z_below))
    for _ in range(max_hits):
        d = caster.distances(np.column_stack([xy[active], z[active]]), _unit(len(active), [0.0, 0.0, 1.0]))
        met = np.isfinite(d)
        active, d = active[met], d[met]
        if not len(active):
            break
        z[active] += d + 1e-4
        for k in active:
            hits[k].append(z[k])
    return hits


def _floor_with_room(hits: list[float], height: float, open_above: bool = True) -> tuple[float, float] | None:
    """(floor, room above it) of the lowest gap between a column's hits at least ``height``
    high, or None. The gap above the last hit counts only where ``open_above``: over a floor
    without a roof it is the sky, over a roofed cave's outer roof it is outside."""
    bounds = list(hits) + ([np.inf] if open_above else [])
    for lower, upper in zip(bounds[:-1], bounds[1:]):
        if upper - lower >= height:
            return lower, upper - lower
    return None


def _seeds(mesh, caster, xs, ys, height: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Grid cells ((K, 2) indices) over the whole mesh with room for the robots above a floor,
    the tallest first (a passage's middle before its edges, a boulder's top or a crawlway), their
    floors (K,), and the stride between them (cells)."""
    stride = max(1, int(np.ceil(np.sqrt(len(xs) * len(ys) / SEED_COLUMNS))))
    ii, jj = np.meshgrid(np.arange(0, len(xs), stride), np.arange(0, len(ys), stride), indexing="ij")
    cells = np.column_stack([ii.ravel(), jj.ravel()])
    hits = _column_hits(caster, np.column_stack([xs[cells[:, 0]], ys[cells[:, 1]]]), mesh.bounds[0][2] - 1.0)
    roofed = sum(len(h) > 1 for h in hits) > sum(len(h) == 1 for h in hits)  # most columns meet a roof
    found = [_floor_with_room(h, height, open_above=not roofed) for h in hits]
    room = {k: f for k, f in enumerate(found) if f is not None}  # cell -> (floor, room above)
    keep = list(room)
    keep.sort(key=lambda k: -min(room[k][1], 1e3))  # stable: ties stay in grid order
    floors = np.array([room[k][0] for k in keep])
    return cells[keep], floors, stride


def _start_seed(mesh, caster, xs, ys, start_xy, height: float) -> tuple[int, int, float]:
    i, j = int(np.argmin(np.abs(xs - start_xy[0]))), int(np.argmin(np.abs(ys - start_xy[1])))
    hits = _column_hits(caster, np.array([[xs[i], ys[j]]]), mesh.bounds[0][2] - 1.0)[0]
    found = _floor_with_room(hits, height)
    if found is None:
        raise WorldError(
            f"world.start ({start_xy[0]:.2f}, {start_xy[1]:.2f}) has no floor with {height:.2f} m "
            "of room above it (world.passage_height)"
        )
    return i, j, found[0]


def _free_space_grid(mesh, caster: RayCaster, res: float, passage: tuple[float, float], start_xy=None) -> _FreeGrid:
    """The drivable floor, grown from the start or, without one, the one with the longest route
    of those grown from the seeds."""
    height, half_width = passage
    lo, hi = mesh.bounds
    xs = np.arange(lo[0], hi[0] + res, res)
    ys = np.arange(lo[1], hi[1] + res, res)
    if start_xy is not None:
        floor = _grow(caster, xs, ys, res, _start_seed(mesh, caster, xs, ys, start_xy, height), height)
        return _FreeGrid.of(xs, ys, res, floor, _wide_enough(floor, res, half_width))
    cells, seed_floors, stride = _seeds(mesh, caster, xs, ys, height)
    if not len(cells):
        raise WorldError(
            f"no floor with {height:.2f} m of room above it found in the mesh (world.passage_height): "
            "give world.start (x, y, yaw) inside it, or check world.scale"
        )
    covered = np.zeros(len(cells), bool)
    seed_area = (stride * res) ** 2
    best, best_route = None, 0.0
    for _ in range(MAX_FLOORS):
        # The seeds no floor holds yet stand for an area; a floor grown from them could not
        # have a route longer than that area one cell wide.
        if covered.all() or (best is not None and (~covered).sum() * seed_area / res < best_route):
            break
        k = int(np.argmax(~covered))  # the tallest seed left
        floor = _grow(caster, xs, ys, res, (*cells[k], seed_floors[k]), height)
        at = floor[cells[:, 0], cells[:, 1]]
        covered |= np.isfinite(at) & (np.abs(at - seed_floors) < 0.5 * height)
        covered[k] = True
        free = _wide_enough(floor, res, half_width)
        route = _route_length(free, res)
        if best is None or route > best_route:
            best, best_route = (floor, free), route
    assert best is not None  # at least one seed is grown
    return _FreeGrid.of(xs, ys, res, *best)


def _route_length(free: np.ndarray, res: float) -> float:
    """How far the robots could drive in ``free``: its area over its width. A strip W wide has
    a mean distance to its edge of W / 4, so area / (4 mean distance) is its length (a square
    room scores 1.5 sides): a long corridor beats a wider room beside it."""
    if not free.any():
        return 0.0
    return float(free.sum() * res**2 / (4.0 * (distance_transform_edt(free)[free] * res).mean()))


def _wide_enough(floor: np.ndarray, res: float, half_width: float) -> np.ndarray:
    """Floor cells at least ``half_width`` from any cell that is not floor."""
    drivable = np.isfinite(floor)
    return drivable & (distance_transform_edt(drivable) * res >= half_width)


def _grow(caster: RayCaster, xs, ys, res: float, seed: tuple[int, int, float], height: float) -> np.ndarray:
    """Floor heights grown from ``seed``, one ring of neighbours per wave: NaN never reached,
    inf reached but not drivable (too steep, too low, or behind a wall)."""
    shape = (len(xs), len(ys))
    floor = np.full(shape, np.nan)
    i0, j0, z0 = seed
    floor[i0, j0] = z0
    frontier = np.array([[i0, j0]])
    offsets = np.array([(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj])
    max_rise = MAX_STEP_SLOPE * res * np.sqrt(2) + 0.02
    while len(frontier):
        cand = (frontier[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
        parent = np.repeat(frontier, len(offsets), axis=0)
        ok = (cand[:, 0] >= 0) & (cand[:, 0] < shape[0]) & (cand[:, 1] >= 0) & (cand[:, 1] < shape[1])
        cand, parent = cand[ok], parent[ok]
        ok = np.isnan(floor[cand[:, 0], cand[:, 1]])
        cand, parent = cand[ok], parent[ok]
        cand, first = np.unique(cand, axis=0, return_index=True)
        parent = parent[first]
        if not len(cand):
            break
        parent_z = floor[parent[:, 0], parent[:, 1]]
        xy = np.column_stack([xs[cand[:, 0]], ys[cand[:, 1]]])
        parent_xy = np.column_stack([xs[parent[:, 0]], ys[parent[:, 1]]])
        top = parent_z + 0.5 * height
        down = caster.distances(np.column_stack([xy, top]), _unit(len(cand), [0.0, 0.0, -1.0]), 0.5 * height + max_rise)
        z = top - down
        roof = caster.distances(np.column_stack([xy, z + 0.02]), _unit(len(cand), [0.0, 0.0, 1.0]), height)
        # A wall between the cells blocks the step even where both cells have a floor.
        step = xy - parent_xy
        length = np.linalg.norm(step, axis=1)
        across = caster.distances(
            np.column_stack([parent_xy, top]), np.column_stack([step / length[:, None], np.zeros(len(cand))]), 1.0
        )
        good = np.isfinite(down) & (np.abs(z - parent_z) <= max_rise) & (roof + 0.02 >= height) & (across > length)
        floor[cand[good, 0], cand[good, 1]] = z[good]
        floor[cand[~good, 0], cand[~good, 1]] = np.inf
        frontier = cand[good]
    return floor
