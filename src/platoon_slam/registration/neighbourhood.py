"""Each sweep registered to the union of its neighbours, not to one sweep at a time.

A sweep's scan lines are 5 degrees apart (13 cm on a wall 1.5 m away, 35 cm at 4 m), so a
point of the next sweep lies up to half a gap from the nearest point of the last one, and a
rough wall is off any surface fitted through that point by its roughness: that, not the
sensor's noise, is most of a registration's heading error (docs/method.md). Among the points of
the sweeps on both sides, which sampled the wall elsewhere, it finds a nearer one. The pairs are
grouped by the sweep that owns their target point; each group is a relative-pose measurement
with the information of its residuals, as a pairwise registration is, and in the graph the
groups add up to every sweep aligned with all its neighbours at once (a multi-view alignment).
The normals, too, are taken again among the neighbours' points, which lie closer than one
sweep's."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.spatial import cKDTree

from ..config import Registration3DConfig
from ..geometry import rotations, se3
from .icp3d import Cloud3D, huber_weights, residuals_along, retract, surface_normals, truncated_solve

ITERATIONS = 3  # Gauss-Newton steps on fixed pairs: the poses start within millimetres of their optimum


@dataclass(frozen=True)
class NeighbourFit:
    other: int  # the neighbour's position in the sequence
    T: np.ndarray  # T_other_sweep (4,4)
    information: np.ndarray  # (6,6), [rotation, translation], right perturbation
    pairs: int


def compact(cloud: Cloud3D) -> Optional[Cloud3D]:
    """The cloud as kept for the whole run: single precision, its source points only as
    targets' indices, without its tree (a union's is built when needed)."""
    if not len(cloud.target):
        return None
    return Cloud3D(
        cloud.target.astype(np.float32), cloud.normals.astype(np.float32), None, cloud.source.astype(np.int32)
    )


def around(t: int, reach: int, count: int) -> range:
    """The positions within ``reach`` of t on each side (t too)."""
    return range(max(0, t - reach), min(count, t + reach + 1))


def _with_cloud(clouds: Sequence[Optional[Cloud3D]], span, t: int) -> list[tuple[int, Cloud3D]]:
    """The sweeps at the positions ``span`` but t that have a cloud: (position, cloud)."""
    return [(i, c) for i in span if i != t and (c := clouds[i]) is not None]


def union_normals(
    clouds: Sequence[Optional[Cloud3D]], poses: Sequence[np.ndarray], t: int, reach: int, cfg: Registration3DConfig
) -> Optional[Cloud3D]:
    """Sweep t with its normals taken again among its neighbours' points too, at the current
    poses: the nearest points of one sweep span several scan lines and smooth the wall over
    ``normal_radius``, the ``neighbour_normal_points`` nearest of five sweeps lie closer
    (docs/method.md). Where the union has no surface, the sweep's own normal stays."""
    cloud = clouds[t]
    if cloud is None:
        return None
    parts = [cloud.target.astype(float)]
    parts += [
        se3.transform_points(se3.inverse(poses[t]) @ poses[i], other.target.astype(float))
        for i, other in _with_cloud(clouds, around(t, reach, len(clouds)), t)
    ]
    at = np.arange(len(cloud.target))
    normals, ok = surface_normals(
        np.vstack(parts),
        cfg.normal_radius,
        cfg.min_planarity,
        cfg.max_curvature,
        cfg.neighbour_normal_points,
        workers=1,
        at=at,
    )
    kept = np.where(ok[:, None], normals, cloud.normals).astype(np.float32)
    return Cloud3D(cloud.target, kept, None, cloud.source)


def neighbour_fits(
    clouds: Sequence[Optional[Cloud3D]], poses: Sequence[np.ndarray], t: int, reach: int, cfg: Registration3DConfig
) -> list[NeighbourFit]:
    """Sweep t's source points matched at the current ``poses`` (world from each sweep's frame)
    to the nearest point of the sweeps within ``reach`` on each side (``neighbour_distance``); per neighbour, the
    relative pose its pairs fit and their information. A group with fewer than
    ``cfg.min_points`` pairs, or whose fit moves more than ``max_correction`` from the current
    relative pose, gives none."""
    return fits_among(clouds, poses, t, around(t, reach, len(clouds)), cfg)


def fits_among(
    clouds: Sequence[Optional[Cloud3D]], poses: Sequence[np.ndarray], t: int, span, cfg: Registration3DConfig
) -> list[NeighbourFit]:
    """As neighbour_fits, against the sweeps at the positions ``span``."""
    source = clouds[t]
    others = _with_cloud(clouds, span, t)
    if source is None or not others:
        return []
    owner, local, matched = _union_pairs(
        source, [c for _, c in others], [se3.inverse(poses[t]) @ poses[i] for i, _ in others], cfg
    )
    fits = []
    for k, (i, other) in enumerate(others):
        pick = owner == k
        if pick.sum() >= cfg.min_points:
            fit = _fit_group(source, matched[pick], other, local[pick], se3.inverse(poses[i]) @ poses[t], cfg)
            if fit is not None:
                fits.append(NeighbourFit(i, *fit, int(pick.sum())))
    return fits


def _union_pairs(source: Cloud3D, others: list, T_t_others: list, cfg: Registration3DConfig):
    """Each source point's nearest point of the union within ``neighbour_distance`` whose normal
    agrees: (which neighbour owns it, its index there, the source point's index), the matched
    ones only."""
    points = np.vstack([se3.transform_points(T, c.target.astype(float)) for c, T in zip(others, T_t_others)])
    normals = np.vstack([c.normals.astype(float) @ T[:3, :3].T for c, T in zip(others, T_t_others)])
    owner = np.concatenate([np.full(len(c.target), k) for k, c in enumerate(others)])
    local = np.concatenate([np.arange(len(c.target)) for c in others])
    dist, idx = cKDTree(points).query(source.points.astype(float), distance_upper_bound=cfg.neighbour_distance)
    found = np.flatnonzero(np.isfinite(dist))
    cos = np.einsum("ij,ij->i", source.normals[source.source[found]], normals[idx[found]])
    keep = np.abs(cos) >= math.cos(math.radians(cfg.max_normal_angle_deg))
    found, idx = found[keep], idx[found[keep]]
    return owner[idx], local[idx], found


def _fit_group(
    source: Cloud3D, matched: np.ndarray, other: Cloud3D, local: np.ndarray, T: np.ndarray, cfg: Registration3DConfig
) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """Gauss-Newton on fixed pairs (the other sweep's points ``local``, the source's points
    ``matched``) from T = T_other_source, along the pairs' normals as the registration takes
    them; (T, information), or None where it moved too far."""
    p = source.points[matched].astype(float)
    q = other.target[local].astype(float)
    n = other.normals[local].astype(float)
    if cfg.objective == "symmetric":
        turned = source.normals[source.source[matched]].astype(float) @ T[:3, :3].T
        n = n + turned * np.sign(np.einsum("ij,ij->i", turned, n))[:, None]
    n /= np.linalg.norm(n, axis=1)[:, None]
    start = T
    for _ in range(ITERATIONS):
        e, J = residuals_along(n, se3.transform_points(T, p), q, p, T[:3, :3])
        w = huber_weights(e, cfg.huber)
        H = J.T @ (w[:, None] * J)
        T = retract(T, -truncated_solve(H, J.T @ (w * e), cfg.weak_ratio))
    moved = se3.inverse(start) @ T
    turned_deg = math.degrees(np.linalg.norm(rotations.so3_log(moved[:3, :3])))
    if np.linalg.norm(moved[:3, 3]) > cfg.max_correction or turned_deg > cfg.max_correction_deg:
        return None
    sigma2 = max(float(np.average(e**2, weights=w)), 1e-8)
    return T, H / sigma2
