"""Scan-to-scan 3D registration of whole lead sweeps, for the 6-DoF graph.

A tilt sweep is a stack of scan lines 5 degrees apart: 13 cm between lines at 1.5 m, 35 cm at
4 m, against 1 cm between the beams of one line. Normals or covariances from the k nearest
neighbours then describe the line, not the surface, and since the lines sit at the same place
relative to the robot in every sweep, GICP pulls consecutive sweeps toward zero motion: in the
32 m tube small_gicp's GICP shortened each 0.85 m step by 3 cm (6 mm at best with 40
neighbours on 5 cm voxels), where the 2D slice ICP is unbiased. So this is an ICP whose
normals come from every neighbour within a radius that spans several lines, only where that
neighbourhood is a surface (a line-shaped one gives no normal), and whose pairs must agree in
normal (a wall point beside the sparse ceiling lines is no ceiling match). Its residual is
taken along the mean of both points' normals (the symmetric objective), not on the target's
tangent plane alone, which the walls' curvature biases. small_gicp's GICP is a peer in the
benchmarks (benchmarks/peers.py).

The information matrix is J^T J / sigma^2 of the residuals at the solution, with
sigma from the residuals, in GTSAM's Pose3 tangent order [rotation (3), translation (3)] with
right perturbation T exp(xi). Where the scans leave a direction unconstrained (a smooth
straight tube's axis) the solution keeps the seed's value along it (truncated solve).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from ..config import Registration3DConfig
from ..geometry import rotations, se3
from ..mapping.point_map import voxel_downsample


@dataclass
class Cloud3D:
    """A sweep prepared once for registration, as the source of one and the target of the next:
    the points where the surface is determined (``target_voxel``) with their normals, and a
    sparser subset of them (``voxel``) as source points."""

    target: np.ndarray  # (M,3)
    normals: np.ndarray  # (M,3)
    tree: Optional[cKDTree]  # on ``target``
    source: np.ndarray  # indices into ``target``
    workers: int = -1  # threads for its k-NN queries (-1: all cores)

    @classmethod
    def prepare(cls, points: np.ndarray, cfg: Registration3DConfig, workers: int = -1) -> "Cloud3D":
        """``workers=1`` where the caller already runs registrations in parallel threads."""
        dense = voxel_downsample(points, cfg.target_voxel)
        normals, ok = surface_normals(dense, cfg.normal_radius, cfg.min_planarity, cfg.max_curvature, workers=workers)
        target = dense[ok]
        # voxel means are one per target voxel already: at a source voxel no larger, every one is a source point
        source = np.arange(len(target)) if cfg.voxel <= cfg.target_voxel else _subsample(target, cfg.voxel)
        return cls(target, normals[ok], cKDTree(target) if len(target) else None, source, workers)

    @property
    def points(self) -> np.ndarray:
        return self.target[self.source]

    def __len__(self) -> int:
        return len(self.source)


def _subsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Index of one point per voxel: the one nearest its centre. (The first in array order
    would favour one side of every voxel, and with range noise the points whose noise moved
    them there: a clockwise bias of 0.003 degrees a step, docs/method.md.)"""
    if not len(points):
        return np.zeros(0, int)
    cells = np.floor(points / voxel)
    off_centre = np.linalg.norm(points - (cells + 0.5) * voxel, axis=1)
    keys = cells.astype(np.int64)
    order = np.lexsort((off_centre, keys[:, 2], keys[:, 1], keys[:, 0]))
    ordered = keys[order]
    new_cell = np.ones(len(order), bool)
    new_cell[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return np.sort(order[new_cell])


def surface_normals(
    points: np.ndarray,
    radius: float,
    min_planarity: float,
    max_curvature: float,
    max_neighbours: int = 32,
    workers: int = -1,
    at: Optional[np.ndarray] = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Normals from the neighbours within ``radius`` (PCA), and which of them are surfaces:
    the middle eigenvalue at least ``min_planarity`` times the largest (a line has none), and
    the smallest at most ``max_curvature`` of their sum (an edge or corner has no one normal).
    ``at``: the indices of the points whose normals are wanted (all by default)."""
    at = np.arange(len(points)) if at is None else at
    if len(points) < 3:
        return np.zeros((len(at), 3)), np.zeros(len(at), bool)
    tree = cKDTree(points)
    k = min(max_neighbours, len(points))
    dist, idx = tree.query(points[at], k=k, distance_upper_bound=radius, workers=workers)
    valid = np.isfinite(dist)
    count = valid.sum(axis=1)
    # Neighbours relative to their query point (no cancellation in the second moments); a
    # missing neighbour is the point itself, which adds zero to every sum.
    idx = np.where(valid, idx, at[:, None])
    rel = [points[:, i][idx] - points[at, i, None] for i in range(3)]
    mean = [r.sum(axis=1) / count for r in rel]
    cov = np.empty((len(at), 3, 3))
    for i in range(3):  # the six distinct entries, each one pass over (N, k)
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.einsum("nk,nk->n", rel[i], rel[j]) / count - mean[i] * mean[j]
    vals, vecs = np.linalg.eigh(cov)
    ok = (
        (count >= 6)
        & (vals[:, 1] >= min_planarity * np.maximum(vals[:, 2], 1e-12))
        & (vals[:, 0] <= max_curvature * vals.sum(axis=1))
    )
    return vecs[:, :, 0], ok


@dataclass(frozen=True)
class Registration3D:
    T: np.ndarray  # T_target_source (4,4)
    converged: bool
    iterations: int
    rmse: float  # point-to-plane, of the inliers (m)
    inliers: int
    fitness: float  # inliers / source points
    information: np.ndarray  # (6,6), [rotation, translation], right perturbation
    last_step: float = np.inf  # size of the final update: small but above tolerance means it
    # was still creeping along a weak direction when the iterations ran out

    def settled(self, cfg: Registration3DConfig) -> bool:
        return self.converged or self.last_step < cfg.settled_step

    def correction(self, seed: np.ndarray) -> tuple[float, float]:
        """How far the result moved from ``seed``: (metres, degrees)."""
        d = se3.inverse(seed) @ self.T
        return float(np.linalg.norm(d[:3, 3])), float(np.degrees(np.linalg.norm(rotations.so3_log(d[:3, :3]))))

    def usable(
        self, seed: np.ndarray, cfg: Registration3DConfig, allow: float = 1.0, min_fitness: Optional[float] = None
    ) -> bool:
        """Settled, matched enough of the source (``min_fitness``, else the config's) and
        within ``allow`` times ``max_correction`` (m, deg) of ``seed``."""
        moved_m, moved_deg = self.correction(seed)
        return bool(
            self.settled(cfg)
            and self.fitness >= (cfg.min_fitness if min_fitness is None else min_fitness)
            and moved_m <= allow * cfg.max_correction
            and moved_deg <= allow * cfg.max_correction_deg
        )


def _matches(source: Cloud3D, target: Cloud3D, T: np.ndarray, gate: float, min_cos: float):
    """Each source point moved by T, its nearest target point within ``gate`` and which pairs
    count: a pair whose normals disagree is two surfaces (a wall point next to the sparse
    ceiling lines), not a match. Returns (moved, target index, mask, the matched source
    points' normals turned by T and signed to face their target's)."""
    moved = se3.transform_points(T, source.points)
    assert target.tree is not None  # an empty target is not registered to
    dist, idx = target.tree.query(moved, distance_upper_bound=gate, workers=target.workers)
    ok = np.isfinite(dist)
    turned = source.normals[source.source[ok]] @ T[:3, :3].T
    cos = np.einsum("ij,ij->i", turned, target.normals[idx[ok]])
    agree = np.abs(cos) >= min_cos
    ok[np.flatnonzero(ok)[~agree]] = False
    return moved, idx, ok, turned[agree] * np.sign(cos[agree])[:, None]


def _along(source: Cloud3D, target: Cloud3D, T: np.ndarray, moved, idx, ok, n: np.ndarray):
    """Residuals n.(T p - q) of the matched pairs along their unit normals n, and their
    Jacobians (N,6)."""
    return residuals_along(n, moved[ok], target.target[idx[ok]], source.points[ok], T[:3, :3])


def residuals_along(n: np.ndarray, moved: np.ndarray, q: np.ndarray, p: np.ndarray, R: np.ndarray):
    """Residuals n.(moved - q) of pairs (p moved to ``moved`` by a pose of rotation R, q)
    along unit normals n, and their Jacobians (N,6) for a right perturbation of the pose."""
    e = np.einsum("ij,ij->i", n, moved - q)
    nR = n @ R  # n^T R per point
    # d/d(omega) of n.R(I + [omega]x)p = (p x R^T n) . omega;  d/dv of n.R v = R^T n . v
    return e, np.hstack([np.cross(p, nR), nR])


def huber_weights(e: np.ndarray, width: float) -> np.ndarray:
    return np.where(np.abs(e) <= width, 1.0, width / np.maximum(np.abs(e), 1e-12))


def _point_to_plane(source: Cloud3D, target: Cloud3D, T: np.ndarray, gate: float, min_cos: float):
    """Residuals on the target's tangent planes, their Jacobians and the mask of matched
    source points."""
    moved, idx, ok, _ = _matches(source, target, T, gate, min_cos)
    return (*_along(source, target, T, moved, idx, ok, target.normals[idx[ok]]), ok)


def _symmetric(source: Cloud3D, target: Cloud3D, T: np.ndarray, gate: float, min_cos: float):
    """Residuals along the mean of both points' normals (Rusinkiewicz 2019), their Jacobians
    and the mask. Zero for two points of one circular arc, where the tangent plane at q alone
    misplaces p by the curvature: in a tube, whose next sweep sees the far wall from closer,
    that biased every step's pitch by -0.04 degrees (docs/method.md). The normals are held for
    the step (the Jacobian leaves out their turning), as there."""
    moved, idx, ok, turned = _matches(source, target, T, gate, min_cos)
    n = turned + target.normals[idx[ok]]
    return (*_along(source, target, T, moved, idx, ok, n / np.linalg.norm(n, axis=1)[:, None]), ok)


_OBJECTIVES = {"symmetric": _symmetric, "point-to-plane": _point_to_plane}


def residuals(
    source: Cloud3D, target: Cloud3D, T: np.ndarray, gate: float, min_cos: float
) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-plane residuals of ``source``'s points moved by T against ``target``'s
    surfaces, and which source points found a surface within ``gate`` (a consistency measure)."""
    if target.tree is None or not len(source):
        return np.zeros(0), np.zeros(len(source), bool)
    e, _, ok = _point_to_plane(source, target, T, gate, min_cos)
    return e, ok


def _min_cos(cfg: Registration3DConfig) -> float:
    return math.cos(math.radians(cfg.max_normal_angle_deg))


def truncated_solve(H: np.ndarray, g: np.ndarray, rel: float) -> np.ndarray:
    vals, vecs = np.linalg.eigh(H)
    keep = vals > rel * max(vals[-1], 1e-12)
    return vecs[:, keep] @ ((vecs[:, keep].T @ g) / vals[keep])


def retract(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    return T @ se3.from_rt(rotations.so3_exp(xi[:3]), xi[3:])


def register3d(source: Cloud3D, target: Cloud3D, seed: np.ndarray, cfg: Registration3DConfig) -> Registration3D:
    """T_target_source aligning ``source`` to ``target``, starting from ``seed``."""
    if len(source) < cfg.min_points or target.tree is None or len(target.target) < cfg.min_points:
        return Registration3D(seed.copy(), False, 0, np.inf, 0, 0.0, np.zeros((6, 6)))
    T, converged, it, step = _icp(source, target, seed, cfg)
    e, J, ok = _OBJECTIVES[cfg.objective](source, target, T, cfg.inlier_distance, _min_cos(cfg))
    if ok.sum() < 6:
        return Registration3D(T, False, it, np.inf, int(ok.sum()), float(ok.mean()), np.zeros((6, 6)))
    sigma2 = max(float(np.sum(e**2) / max(len(e) - 6, 1)), 1e-8)
    return Registration3D(
        T, converged, it, float(np.sqrt(np.mean(e**2))), int(ok.sum()), float(ok.mean()), J.T @ J / sigma2, step
    )


def _icp(source: Cloud3D, target: Cloud3D, seed: np.ndarray, cfg: Registration3DConfig):
    """Gauss-Newton with Huber weights and a shrinking correspondence gate: point-to-plane until
    it settles, then the configured objective until it converges. The symmetric objective alone
    has a narrow basin in rotation: two planes turned apart fit one curved surface along their
    mean normal (a loop closure seeded 20 degrees off settled 17 degrees off, where
    point-to-plane reached the truth)."""
    T, gate, step = seed.copy(), cfg.max_distance, np.inf
    objective, final = _point_to_plane, _OBJECTIVES[cfg.objective]
    for it in range(1, cfg.iterations + 1):
        e, J, ok = objective(source, target, T, gate, _min_cos(cfg))
        if ok.sum() < cfg.min_points:
            return T, False, it, step
        w = huber_weights(e, cfg.huber)
        H = J.T @ (w[:, None] * J)
        delta = -truncated_solve(H, J.T @ (w * e), cfg.weak_ratio)
        T = retract(T, delta)
        step = float(np.linalg.norm(delta))
        rmse = float(np.sqrt(np.average(e**2, weights=w)))
        gate = max(cfg.inlier_distance, min(gate, 4.0 * rmse + cfg.inlier_distance))
        if objective is not final and step < cfg.settled_step:
            objective = final
        elif step < cfg.tolerance:
            return T, True, it, step
    return T, False, cfg.iterations, step
