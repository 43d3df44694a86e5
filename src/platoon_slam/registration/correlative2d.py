"""Exhaustive 2D scan-to-submap matching by multi-resolution branch and bound (Olson, ICRA 2009;
Hess et al., "Real-time loop closure in 2D LIDAR SLAM", ICRA 2016).

Every pose in a window — offsets on the grid's cells, headings a step apart that moves the
farthest point by about one cell — is scored by how well all the scan's points land on the
submap: the mean of the grid's likelihood at them (mapping/likelihood_grid.py), not a local
fit's residual, so a search from a seed metres off finds the one best pose, not the nearest
local minimum. Blocks of 2^h × 2^h offsets are scored on the max-pooled level h, an upper
bound of every offset in the block, and only blocks that could still beat the best pose found
so far are split, level by level (each level one vectorised call; a greedy descent from the
best block gives the bound to prune with).

The search also keeps every pose within ``keep`` of the best score, the top of the response
surface: its spread about the best is the match's covariance (a corridor leaves a ridge along
its axis), and the best pose of it that is not connected to the best one — through poses of
the top, a cell or a heading step apart — is a second peak, the rival (a repeated room), what
the uniqueness test reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..geometry import se2
from ..mapping.likelihood_grid import LEVELS, LikelihoodGrid

CHUNK = 4_000_000  # point lookups per vectorised call: bounds the memory of one call
HEADING_REACH = 10.0  # m: the heading step is the one cell at this range (0.29 deg at 5 cm)


@dataclass(frozen=True)
class Match:
    T: np.ndarray  # (3, 3) SE(2): the scan's pose in the submap's frame
    score: float  # mean likelihood of the scan's points there, 0-1
    covariance: np.ndarray  # (3, 3) of [x, y, theta] (m, rad), the top of the response surface about T
    rival: float  # the best score of a second peak of the top, over the score (0: the top is one peak or ridge)
    rival_offset: float  # how far that peak's best pose lies from T (m)
    scored: int  # candidates scored, at every level


@dataclass(frozen=True)
class _Search:
    grid: LikelihoodGrid
    inner: np.ndarray  # (R, Ni) int32: the flat cell, at offset 0, of each point no offset takes off the grid
    outer: np.ndarray  # (R, No, 2) int32: the cells of the other points, checked at each lookup
    count: int  # points in all
    angles: np.ndarray  # (R,) the headings (rad)
    origin: np.ndarray  # (2,) the seed's position (m)
    window: int  # offsets reach -window..window cells


def heading_step(points: np.ndarray, resolution: float) -> float:
    """The heading step that moves the farthest point (its 98th percentile range, at most
    ``HEADING_REACH``) by one cell: farther points move more, which the ICP refinement takes up."""
    reach = min(max(float(np.percentile(np.linalg.norm(points, axis=1), 98)), 2 * resolution), HEADING_REACH)
    return math.acos(1.0 - resolution**2 / (2.0 * reach**2))


def match(
    grid: LikelihoodGrid,
    points: np.ndarray,
    seed: np.ndarray,
    linear_window: float,
    angular_window: float,
    min_score: float,
    keep: float = 0.9,
    nearest: bool = False,
) -> Optional[Match]:
    """The best pose of ``points`` ((N, 2), the scan's frame) on ``grid`` within ``linear_window``
    (m, each axis) and ``angular_window`` (rad) of ``seed`` (SE(2), the scan in the submap's
    frame), if it scores at least ``min_score``; with ``nearest``, the pose of the top nearest
    the seed instead (relative to the window): along a corridor's ridge, where the seed (the
    wheels) knows better than the walls."""
    if len(points) == 0:  # a scan without points (a 3D scan without vertical structure) matches nowhere
        return None
    levels = len(grid.pyramid)
    window = max(0, math.ceil(linear_window / grid.resolution))
    top = min(levels - 1, max(0, math.ceil(math.log2(2 * window + 1))))
    search = _prepare(grid, points, seed, window, angular_window, 2**top)
    cand = _top_candidates(search, top)
    scores = _score(search, top, cand)
    scored, threshold, best = len(cand), min_score, None
    for level in range(top, 0, -1):
        alive = scores >= threshold
        cand, scores = cand[alive], scores[alive]
        if not len(cand):
            return None
        leaf, leaf_score, work = _descend(search, level, cand[int(np.argmax(scores))])
        scored += work
        if best is None or leaf_score > best[1]:
            best = (leaf, leaf_score)
            threshold = max(min_score, keep * leaf_score)
        cand = _children(search, cand[scores >= threshold], level)
        scores = _score(search, level - 1, cand)
        scored += len(cand)
    if not len(scores) or scores.max() < min_score:
        return None
    top_of_surface = scores >= max(min_score, keep * scores.max())
    return _result(search, cand[top_of_surface], scores[top_of_surface], scored, nearest)


def _prepare(grid, points, seed, window: int, angular_window, block: int) -> _Search:
    """The headings and each heading's points' cells; a point whose cell stays on the grid for
    every offset of the window (from -window to window + block) is looked up unchecked."""
    step = heading_step(points, grid.resolution)
    count = math.ceil(angular_window / step)
    theta0 = math.atan2(seed[1, 0], seed[0, 0])
    angles = theta0 + step * np.arange(-count, count + 1)
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x, y = points[:, 0][None], points[:, 1][None]
    rotated = np.stack([c * x - s * y, s * x + c * y], axis=-1) + seed[:2, 2]
    base = grid.cells(rotated.reshape(-1, 2)).reshape(len(angles), len(points), 2)
    shape = np.array(grid.likelihood.shape)
    safe = np.all((base >= window) & (base < shape - window - block), axis=(0, 2))
    inner = (base[:, safe, 0] * shape[1] + base[:, safe, 1]).astype(np.int32)
    outer = base[:, ~safe].astype(np.int32)
    return _Search(grid, inner, outer, len(points), angles, seed[:2, 2].copy(), window)


def _top_candidates(search: _Search, level: int) -> np.ndarray:
    """(M, 3) int [heading, offset i, offset j]: blocks of 2^level offsets covering the window."""
    starts = np.arange(-search.window, search.window + 1, 2**level)
    r, i, j = np.meshgrid(np.arange(len(search.angles)), starts, starts, indexing="ij")
    return np.column_stack([r.ravel(), i.ravel(), j.ravel()]).astype(np.int32)


def _children(search: _Search, cand: np.ndarray, level: int) -> np.ndarray:
    """The four blocks of 2^(level-1) offsets of each block, those that start inside the window."""
    s = 2 ** (level - 1)
    out = np.repeat(cand, 4, axis=0)
    out[:, 1] += np.tile([0, s, 0, s], len(cand))
    out[:, 2] += np.tile([0, 0, s, s], len(cand))
    return out[(out[:, 1] <= search.window) & (out[:, 2] <= search.window)]


def _score(search: _Search, level: int, cand: np.ndarray) -> np.ndarray:
    """Each candidate's mean likelihood on pyramid level ``level`` (an upper bound above 0)."""
    grid = search.grid.pyramid[level]
    flat = grid.ravel()
    out = np.empty(len(cand), dtype=np.float64)
    per_call = max(1, CHUNK // max(search.count, 1))
    for at in range(0, len(cand), per_call):
        part = cand[at : at + per_call]
        shift = part[:, 1] * grid.shape[1] + part[:, 2]
        total = flat[search.inner[part[:, 0]] + shift[:, None]].sum(axis=1, dtype=np.int64).astype(np.float64)
        if search.outer.shape[1]:
            cells = search.outer[part[:, 0]]
            i = cells[..., 0] + part[:, 1, None]
            j = cells[..., 1] + part[:, 2, None]
            inside = (i.view(np.uint32) < grid.shape[0]) & (j.view(np.uint32) < grid.shape[1])  # negative: past the end
            total += (flat[np.where(inside, i * grid.shape[1] + j, 0)] * inside).sum(axis=1, dtype=np.int64)
        out[at : at + per_call] = total / (LEVELS * search.count)
    return out


def _descend(search: _Search, level: int, block: np.ndarray) -> tuple[np.ndarray, float, int]:
    """From ``block`` at ``level`` down to one offset, always into the best-scoring quarter: a
    pose whose score bounds the search from below. Returns it, its score, the work done."""
    work = 0
    for h in range(level, 0, -1):
        children = _children(search, block[None], h)
        scores = _score(search, h - 1, children)
        work += len(children)
        block = children[int(np.argmax(scores))]
    return block, float(scores.max()), work


def _peaks(leaves: np.ndarray) -> np.ndarray:
    """A label per pose of the top: poses joined through others at most two steps apart (cells
    or headings; a one-step gap the discretisation leaves does not split a ridge) share one."""
    if len(leaves) == 1:
        return np.zeros(1, dtype=int)
    pairs = cKDTree(leaves.astype(float)).query_pairs(2.0, output_type="ndarray")
    links = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(leaves), len(leaves)))
    return connected_components(links, directed=False)[1]


def _result(search: _Search, leaves: np.ndarray, scores: np.ndarray, scored: int, nearest: bool) -> Match:
    res = search.grid.resolution
    poses = np.column_stack(
        [search.origin[0] + leaves[:, 1] * res, search.origin[1] + leaves[:, 2] * res, search.angles[leaves[:, 0]]]
    )
    if nearest:
        reach = np.array([max(search.window, 1), max(search.window, 1), max(len(search.angles) // 2, 1)])
        offsets = np.column_stack([leaves[:, 1], leaves[:, 2], leaves[:, 0] - len(search.angles) // 2]) / reach
        b = int(np.argmin(np.sum(offsets**2, axis=1)))
    else:
        b = int(np.argmax(scores))
    d = poses - poses[b]
    weights = scores / scores.sum()
    step = float(search.angles[1] - search.angles[0]) if len(search.angles) > 1 else math.radians(0.5)
    floor = np.diag([res**2 / 12, res**2 / 12, step**2 / 12])  # a cell's and a heading step's own spread
    covariance = (weights[:, None] * d).T @ d + floor
    labels = _peaks(leaves)
    other = labels != labels[b]
    rival, offset = 0.0, 0.0
    if other.any():
        r = int(np.flatnonzero(other)[np.argmax(scores[other])])
        rival, offset = float(scores[r] / scores[b]), float(np.hypot(d[r, 0], d[r, 1]))
    T = se2.from_xytheta(*poses[b])
    return Match(T, float(scores[b]), covariance, rival, offset, scored)
