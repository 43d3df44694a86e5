"""Trajectory and map metrics against ground truth (the only module family that reads it).

ATE and RPE follow evo's definitions (APE of the translation after an SE(3) Umeyama alignment;
RPE over pose pairs a given path distance apart), so the numbers agree with `evo_ape` /
`evo_rpe` on the same TUM files (tested with evo as a test-only dependency).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..geometry import rotations, se3


def umeyama(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T (4,4) minimising sum |T source_i - target_i|^2 over rotations and translations."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    cov = (target - mu_t).T @ (source - mu_s) / len(source)
    u, _, vt = np.linalg.svd(cov)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1.0
    rot = u @ s @ vt
    return se3.from_rt(rot, mu_t - rot @ mu_s)


def ate_rmse(est: np.ndarray, gt: np.ndarray) -> float:
    """Absolute trajectory error (translation RMSE, m) after SE(3) alignment; (N,4,4) poses."""
    T = umeyama(est[:, :3, 3], gt[:, :3, 3])
    err = se3.transform_points(T, est[:, :3, 3]) - gt[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def rpe_pairs(gt: np.ndarray, delta: float) -> list[tuple[int, int]]:
    """evo's consecutive pairs for a delta in metres: from the first pose, each next pose
    after at least ``delta`` of true path, and so on from there."""
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    ids, travelled = [0], 0.0
    for i, step in enumerate(steps, start=1):
        travelled += step
        if travelled >= delta:
            ids.append(i)
            travelled = 0.0
    return list(zip(ids, ids[1:]))


def rpe_translation(est: np.ndarray, gt: np.ndarray, delta: float = 1.0) -> np.ndarray:
    """Translation part of the relative pose error for each pair ``delta`` metres apart (m)."""
    errs = []
    for i, j in rpe_pairs(gt, delta):
        rel_est = se3.inverse(est[i]) @ est[j]
        rel_gt = se3.inverse(gt[i]) @ gt[j]
        errs.append(np.linalg.norm((se3.inverse(rel_gt) @ rel_est)[:3, 3]))
    return np.array(errs)


def poses_at(stamps: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The trajectory (integer-nanosecond ``stamps``, increasing; (N,4,4) ``poses``) at the
    stamps ``at``, interpolated on SE(3) between the two poses either side (the end pose
    beyond either end)."""
    at = np.asarray(at, dtype=np.int64)
    later = np.clip(np.searchsorted(stamps, at, side="left"), 1, max(len(stamps) - 1, 1))
    out = np.empty((len(at), 4, 4))
    for n, (t, k) in enumerate(zip(at, later)):
        if len(stamps) == 1 or t <= stamps[0]:
            out[n] = poses[0]
        elif t >= stamps[-1]:
            out[n] = poses[-1]
        else:
            a, b = poses[k - 1], poses[k]
            fraction = (t - stamps[k - 1]) / (stamps[k] - stamps[k - 1])
            out[n] = a @ se3.exp(fraction * se3.log(se3.inverse(a) @ b))
    return out


def relation_errors(
    stamps: np.ndarray, poses: np.ndarray, first: np.ndarray, second: np.ndarray, relative: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Kümmerle et al.'s (2009) relation errors: for each relation, the estimate's displacement
    delta = x_i^-1 x_j between the stamps ``first`` and ``second`` against the relation's
    ``relative`` (delta*), as E = delta*^-1 delta; its translation's norm (m) and its angle
    (degrees). The translation's norm is |t(delta) - t(delta*)|: it does not depend on which
    frame the difference is written in."""
    a, b = poses_at(stamps, poses, first), poses_at(stamps, poses, second)
    trans, rot = np.empty(len(first)), np.empty(len(first))
    for n in range(len(first)):
        error = se3.inverse(relative[n]) @ se3.inverse(a[n]) @ b[n]
        trans[n] = np.linalg.norm(error[:3, 3])
        rot[n] = math.degrees(np.linalg.norm(rotations.so3_log(error[:3, :3])))
    return trans, rot


def start_anchor(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """T_world_estimate placing the estimate's first pose on the true one, by position and
    heading only: both frames are gravity-levelled, so neither start's roll and pitch (the
    floor under the robot, or the IMU's reading of it) is part of the frame."""
    return _level(gt[0]) @ se3.inverse(_level(est[0]))


def _level(pose: np.ndarray) -> np.ndarray:
    return se3.from_rt(rotations.rot_z(rotations.to_rpy(pose[:3, :3])[2]), pose[:3, 3])


def end_error(est: np.ndarray, gt: np.ndarray) -> float:
    """End-position error with the estimate anchored at the true start (no fitting), m."""
    return float(np.linalg.norm((start_anchor(est, gt) @ est[-1])[:3, 3] - gt[-1][:3, 3]))


def vertical_errors(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Height error of every pose with the estimate anchored at the true start, m."""
    return (start_anchor(est, gt) @ est)[:, 2, 3] - gt[:, 2, 3]


class Surface:
    """A mesh prepared for exact nearest-point queries.

    Large triangles are first split to edges below ``max_edge``; candidate triangles are then
    the ``candidates`` nearest by centroid, and the exact point-triangle distance is taken over
    them. A point nearer than about ``max_edge`` to the surface gets its exact distance.
    """

    def __init__(self, mesh: trimesh.Trimesh, candidates: int = 12, max_edge: float = 0.3):
        if mesh.edges_unique_length.max() > max_edge:
            verts, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=max_edge)
            mesh = trimesh.Trimesh(verts, faces, process=False)
        self.triangles = mesh.triangles
        self.normals = np.cross(
            self.triangles[:, 1] - self.triangles[:, 0], self.triangles[:, 2] - self.triangles[:, 0]
        )
        self.normals /= np.linalg.norm(self.normals, axis=1, keepdims=True)
        self.candidates = min(candidates, len(self.triangles))
        self.tree = cKDTree(self.triangles.mean(axis=1))

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distances (N,), closest surface points (N,3), their triangles' indices (N,))."""
        _, idx = self.tree.query(points, k=self.candidates)
        idx = idx.reshape(len(points), -1)
        best, closest, face = np.full(len(points), np.inf), np.zeros_like(points), np.zeros(len(points), int)
        for k in range(idx.shape[1]):
            c = _closest_on_triangles(points, self.triangles[idx[:, k]])
            d = np.linalg.norm(points - c, axis=1)
            better = d < best
            best[better], closest[better], face[better] = d[better], c[better], idx[better, k]
        return best, closest, face


def align_to_surface(
    points: np.ndarray, surface: Surface, iterations: int = 20, sample: int = 50_000, seed: int = 0
) -> np.ndarray:
    """T (4,4) moving ``points`` rigidly onto the surface (point-to-plane ICP against the
    mesh's closest points, trimmed at 3 x the median distance): the map's shape error without
    its drift as one rigid body, the way a map is compared with a survey (cloud-to-mesh
    distances after fine registration). Steps are capped (0.05 rad, 0.5 m) so that a map far
    from the surface does not fling the fit away."""
    rng = np.random.default_rng(seed)
    sub = points[rng.choice(len(points), sample, replace=False)] if len(points) > sample else points
    T = np.eye(4)
    start = np.median(surface.nearest(sub)[0])
    for _ in range(iterations):
        moved = se3.transform_points(T, sub)
        d, closest, face = surface.nearest(moved)
        keep = d <= max(3.0 * np.median(d), 1e-4)
        p, n = moved[keep], surface.normals[face[keep]]
        J = np.hstack([np.cross(p, n), n])  # d(n.(R p + t))/d(rotation, translation) at zero
        r = np.einsum("ij,ij->i", n, p - closest[keep])
        delta = np.linalg.lstsq(J, -r, rcond=None)[0]
        delta *= min(
            1.0, 0.05 / max(float(np.linalg.norm(delta[:3])), 1e-12), 0.5 / max(float(np.linalg.norm(delta[3:])), 1e-12)
        )
        T = se3.from_rt(rotations.so3_exp(delta[:3]), delta[3:]) @ T
        if np.linalg.norm(delta) < 1e-7:
            break
    # A map far from any surface (a failed estimate) has no fit: never report one worse than none.
    return T if np.median(surface.nearest(se3.transform_points(T, sub))[0]) <= start else np.eye(4)


def coverage(
    mesh: trimesh.Trimesh,
    cloud: np.ndarray,
    path: np.ndarray,
    within: float = 0.05,
    reach: float = 4.0,
    samples: int = 200_000,
    seed: int = 0,
) -> float:
    """The share of the true surface the lasers could reach (within ``reach`` of ``path``, the
    true sensor positions) that has a map point within ``within``: over ``samples`` points
    drawn evenly by area (seeded)."""
    points = np.asarray(trimesh.sample.sample_surface(mesh, samples, seed=seed)[0])
    points = points[np.isfinite(cKDTree(path).query(points, distance_upper_bound=reach)[0])]
    if not len(points) or not len(cloud):
        return 0.0
    return float(np.isfinite(cKDTree(cloud).query(points, distance_upper_bound=within)[0]).mean())


def _closest_on_triangles(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Vectorised closest points of triangles (N,3,3) to points (N,3) (Ericson, Real-Time Collision
    Detection, 5.1.5: the closest point by Voronoi regions)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    closest = np.empty_like(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        closest[:] = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        # Edges (in reverse priority, so that vertices win where they apply).
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        closest[m] = (b + (c - b) * t[:, None])[m]
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        closest[m] = (a + ac * t[:, None])[m]
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        closest[m] = (a + ab * t[:, None])[m]
    closest[(d6 >= 0) & (d5 <= d6)] = c[(d6 >= 0) & (d5 <= d6)]
    closest[(d3 >= 0) & (d4 <= d3)] = b[(d3 >= 0) & (d4 <= d3)]
    closest[(d1 <= 0) & (d2 <= 0)] = a[(d1 <= 0) & (d2 <= 0)]
    return closest


def length_along_path(points: np.ndarray, path: np.ndarray, corridor: float = 4.0) -> float:
    """Extent of a map along a path, as the paper measures a tube's length from its map.

    Each point within ``corridor`` of the path is given the arc length of its projection
    onto the path (extended straight beyond both ends); the length is the spread of those.
    ``path`` is (N,3) (a sloping tube is longer than its plan) or (N,2) for a plan.
    """
    dim = path.shape[1]
    points = points[:, :dim]
    seg = np.diff(path, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-9
    seg, seg_len, starts = seg[keep], seg_len[keep], path[:-1][keep]
    s0 = np.concatenate([[0.0], np.cumsum(seg_len)])[:-1]
    tree = cKDTree(starts + 0.5 * seg)
    _, k = tree.query(points)
    u = seg[k] / seg_len[k, None]
    rel = points - starts[k]
    t = np.einsum("ij,ij->i", rel, u)
    lateral = np.linalg.norm(rel - t[:, None] * u, axis=1)
    inner = (k > 0) & (k < len(seg) - 1)
    t[inner] = np.clip(t[inner], 0.0, seg_len[k[inner]])  # only the ends extend
    arc = (s0[k] + t)[lateral < corridor]
    return float(arc.max() - arc.min()) if len(arc) else 0.0


def rectangle_sides(
    points: np.ndarray, bin_size: float = 0.01, wall_band=(0.3, 2.5), search_deg: float = 3.0
) -> tuple[float, float]:
    """The sides of a rectangular corridor loop measured on its map, as the paper measured its
    hallway (Sec. 4.1): along each axis the four strongest wall planes (both walls of the two
    corridors running across it), each corridor's centre midway between its walls, the side
    the distance between the two centres. The map is first turned (within ``search_deg``) to
    where its walls are sharpest. Door recesses and pillars make weaker planes and are passed
    over. Returns (side along x, side along y) in the map's first heading."""
    walls = points[(points[:, 2] > wall_band[0]) & (points[:, 2] < wall_band[1]), :2]

    def peaks(values: np.ndarray, count: int = 4, apart: float = 0.5) -> np.ndarray:
        hist, edges = np.histogram(values, bins=np.arange(values.min(), values.max() + bin_size, bin_size))
        order = np.argsort(hist)[::-1]
        chosen: list = []
        for i in order:
            if all(abs(i - j) * bin_size >= apart for j in chosen):
                chosen.append(i)
            if len(chosen) == count:
                break
        return np.sort(edges[chosen] + bin_size / 2)

    def sharpness(angle: float) -> float:
        c, s = math.cos(angle), math.sin(angle)
        rotated = walls @ np.array([[c, -s], [s, c]])
        return sum(
            np.histogram(v, bins=np.arange(v.min(), v.max() + bin_size, bin_size))[0].astype(float).max()
            for v in rotated.T
        )

    angles = np.radians(np.arange(-search_deg, search_deg + 1e-9, 0.05))
    best = angles[int(np.argmax([sharpness(a) for a in angles]))]
    c, s = math.cos(best), math.sin(best)
    rotated = walls @ np.array([[c, -s], [s, c]])
    sides = []
    for axis in range(2):
        p = peaks(rotated[:, axis])
        sides.append(float((p[2] + p[3]) / 2 - (p[0] + p[1]) / 2))
    return sides[0], sides[1]
