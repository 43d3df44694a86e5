"""Submap grids and the exhaustive scan-to-submap search against independent truth: the
branch and bound against brute force over the same window, the pose it finds against the
room's true geometry from seeds metres off, a corridor's ridge and a repeated room's second
peak against what their geometry allows, the pyramid against a brute max filter."""

import math

import numpy as np
import pytest
from scipy import ndimage

from platoon_slam.config import ScanMappingConfig
from platoon_slam.geometry import se2
from platoon_slam.graph.closures2d import search
from platoon_slam.mapping import likelihood_grid, submaps
from platoon_slam.registration import correlative2d

from test_single_robot import _ranges

ANGLES = -math.pi / 2 + np.arange(181) * (math.pi / 180)


def _scan(walls, pose, rng, noise=0.005) -> np.ndarray:
    r = _ranges(pose, ANGLES, walls)
    ok = np.isfinite(r) & (r < 30)
    r = np.where(ok, r + rng.normal(0, noise, len(ANGLES)), 0.0)
    return np.column_stack([r * np.cos(ANGLES), r * np.sin(ANGLES)])[ok]


def _box(x0, y0, x1, y1) -> list:
    return [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]


# A 10 x 7 m room with a pillar, an alcove and a post: no symmetry to fool a search.
ROOM = np.array(
    [*_box(0, 0, 10, 7), *_box(3, 2, 4, 3), [6, 7, 6, 8], [6, 8, 8, 8], [8, 8, 8, 7], *_box(7.5, 1.0, 7.8, 1.3)],
    float,
)
VIEWS = [(2.0, 5.0, 0.0), (5.0, 5.5, -0.6), (8.0, 4.0, -1.6), (6.0, 1.5, 3.0), (1.5, 1.5, 0.8)]


def _grid(walls, views, rng, **kw):
    scans = [_scan(walls, v, rng) for v in views]
    return likelihood_grid.build(scans, np.array([se2.from_xytheta(*v) for v in views]), **kw)


def test_the_pyramid_is_the_max_over_each_block_and_beams_mark_free_and_occupied():
    grid = _grid(ROOM, VIEWS, np.random.default_rng(0), levels=4)
    for h in range(1, 4):
        size = 2**h  # level h at (i, j): the max over [i, i + size) x [j, j + size)
        padded = np.pad(grid.likelihood, ((0, size), (0, size)))
        brute = ndimage.maximum_filter(padded, size=size, origin=-(size // 2))[
            : grid.likelihood.shape[0], : grid.likelihood.shape[1]
        ]
        np.testing.assert_array_equal(grid.pyramid[h], brute)
    # the room's middle is free, its walls occupied, beyond them unknown (neither)
    cell = lambda x, y: tuple(grid.cells(np.array([[x, y]]))[0])  # noqa: E731
    assert grid.free[cell(5.0, 4.0)] and not grid.occupied[cell(5.0, 4.0)]
    assert grid.occupied[cell(10.0, 3.5)] or grid.occupied[cell(9.99, 3.5)]
    assert not grid.free[cell(10.3, 3.5)] and grid.likelihood[cell(10.3, 3.5)] == 0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_branch_and_bound_finds_the_best_pose_brute_force_finds(seed):
    rng = np.random.default_rng(seed)
    grid = _grid(ROOM, VIEWS, rng)
    true = se2.from_xytheta(rng.uniform(2, 8), rng.uniform(1.5, 5.5), rng.uniform(-3, 3))
    points = _scan(ROOM, se2.to_xytheta(true), rng)[::2]
    seed_pose = true @ se2.from_xytheta(rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-0.1, 0.1))
    found = correlative2d.match(grid, points, seed_pose, 0.5, math.radians(8), min_score=0.1)
    window = math.ceil(0.5 / grid.resolution)
    search_ = correlative2d._prepare(grid, points, seed_pose, window, math.radians(8), 1)
    r, i, j = np.meshgrid(
        np.arange(len(search_.angles)), np.arange(-window, window + 1), np.arange(-window, window + 1), indexing="ij"
    )
    every = np.column_stack([r.ravel(), i.ravel(), j.ravel()]).astype(np.int32)
    brute = correlative2d._score(search_, 0, every)
    assert found.score == pytest.approx(brute.max(), abs=1e-6)
    assert found.scored < len(every) / 8  # and it scored a small part of the window to know it


def test_a_score_is_the_mean_likelihood_where_the_pose_puts_the_points_on_the_grid_or_off_it():
    rng = np.random.default_rng(7)
    grid = _grid(ROOM, VIEWS, rng)
    points = rng.uniform(-10, 10, (200, 2))  # many land off the grid for some offsets, some for all
    seed = se2.from_xytheta(5.0, 3.5, 0.4)
    window, level = 30, 3
    search_ = correlative2d._prepare(grid, points, seed, window, math.radians(6), 2**level)
    assert search_.outer.shape[1] > 30 and search_.inner.shape[1] > 30  # both of _score's paths
    cand = np.column_stack(
        [rng.integers(0, len(search_.angles), 300), rng.integers(-window, window + 1, (300, 2))]
    ).astype(np.int32)
    scores = correlative2d._score(search_, level, cand)
    layer = grid.pyramid[level]
    for (r, i, j), score in zip(cand, scores):
        # the cells at the candidate's heading, moved by its offset in whole cells, looked up one by one
        cells = grid.cells(se2.transform_points(se2.from_xytheta(seed[0, 2], seed[1, 2], search_.angles[r]), points))
        cells += [i, j]
        on = np.all((cells >= 0) & (cells < layer.shape), axis=1)
        expected = layer[cells[on, 0], cells[on, 1]].astype(float).sum() / (likelihood_grid.LEVELS * len(points))
        assert score == pytest.approx(expected, abs=1e-12), (r, i, j)


def test_a_seed_metres_and_degrees_off_comes_back_to_the_true_pose():
    rng = np.random.default_rng(4)
    grid = _grid(ROOM, VIEWS, rng)
    true = se2.from_xytheta(4.6, 4.2, 2.2)
    points = _scan(ROOM, se2.to_xytheta(true), rng)
    seed = true @ se2.from_xytheta(1.8, -1.5, math.radians(17))
    found = correlative2d.match(grid, points, seed, 3.0, math.radians(25), min_score=0.3)
    error = se2.to_xytheta(se2.inverse(true) @ found.T)
    assert math.hypot(error[0], error[1]) <= 1.5 * grid.resolution
    assert abs(error[2]) <= correlative2d.heading_step(points, grid.resolution)
    assert found.rival == 0.0
    # a window that does not hold the true pose finds nothing as good
    far = correlative2d.match(grid, points, true @ se2.from_xytheta(0, 0, 1.2), 0.3, math.radians(5), found.score * 0.9)
    assert far is None


def test_a_corridor_is_one_ridge_along_its_axis_kept_as_a_weak_closure():
    walls = np.array([[-30, 0, 30, 0], [-30, 2.4, 30, 2.4]], float)  # 60 m of featureless corridor
    rng = np.random.default_rng(5)
    views = [(x, 1.2, 0.0) for x in (-3.0, -1.5, 0.0, 1.5, 3.0)]
    grid = _grid(walls, views, rng)
    true = se2.from_xytheta(0.4, 1.1, 0.05)
    points = _scan(walls, se2.to_xytheta(true), rng)
    found = correlative2d.match(grid, points, true @ se2.from_xytheta(0.5, 0.3, 0.05), 1.5, math.radians(10), 0.3)
    assert found.rival == 0.0  # one connected top: a ridge, not two peaks
    sigma_along, sigma_across = math.sqrt(found.covariance[0, 0]), math.sqrt(found.covariance[1, 1])
    assert sigma_along > 0.3 and sigma_across < 0.05, (sigma_along, sigma_across)
    assert abs(se2.to_xytheta(found.T)[1] - 1.1) <= 1.5 * grid.resolution  # across, it is exact


def test_two_identical_rooms_are_two_peaks_and_the_closure_is_refused():
    rooms = np.array(
        [*_box(0, 0, 4, 3), *_box(4, 0, 8, 3), *_box(1.4, 1.2, 1.8, 1.6), *_box(5.4, 1.2, 5.8, 1.6)], float
    )
    rooms = rooms[~np.all(rooms == [4, 0, 4, 3], axis=1) & ~np.all(rooms == [4, 3, 4, 0], axis=1)]
    rooms = np.vstack([rooms, [[4, 0, 4, 1.0], [4, 2.0, 4, 3]]])  # a doorway between them
    rng = np.random.default_rng(6)
    views = [(2.0, 0.6, 0.3), (3.0, 2.5, -2.0), (6.0, 0.6, 0.3), (7.0, 2.5, -2.0), (4.0, 1.5, 0.0)]
    grid = _grid(rooms, views, rng)
    inside = se2.from_xytheta(2.7, 0.8, 2.0)
    points = _scan(rooms, se2.to_xytheta(inside), rng)
    points = points[np.linalg.norm(points, axis=1) < 2.0]  # it sees its room only, not through the door
    found = correlative2d.match(grid, points, inside @ se2.from_xytheta(2.0, 0, 0), 3.0, math.radians(10), 0.3)
    assert found.rival > 0.9 and found.rival_offset > 1.0  # a peak of its own, far off the best
    verdict = search(
        grid,
        np.zeros((0, 2)),
        points,
        inside @ se2.from_xytheta(2.0, 0, 0),
        (3.0, math.radians(10)),
        ScanMappingConfig(),
    )
    assert verdict is not None and not verdict[0] and verdict[1].startswith("ambiguous")


def test_submaps_hold_overlapping_runs_of_scans_in_their_first_scans_frame():
    chain = [se2.from_xytheta(0.5 * k, 0.0, 0.01 * k) for k in range(60)]
    finished = [submaps.finished_by(k, 20) for k in range(60)]
    assert [k for k, s in enumerate(finished) if s is not None] == [19, 29, 39, 49, 59]
    assert [s for s in finished if s is not None] == [0, 1, 2, 3, 4]
    one = submaps.make(1, 20, chain)
    assert one.nodes == tuple(range(10, 30)) and one.anchor == 10
    np.testing.assert_allclose(one.poses[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(one.poses[5], se2.inverse(chain[10]) @ chain[15], atol=1e-12)


def test_a_scan_without_points_matches_nowhere():
    """A 3D scan in the open has no vertical structure: its empty 2D scan finds no closure."""
    rng = np.random.default_rng(3)
    walls = rng.uniform(-5, 5, (300, 2))
    grid = likelihood_grid.build([walls], np.eye(3)[None], 0.1, 0.1, 5)
    assert correlative2d.match(grid, np.zeros((0, 2)), np.eye(3), 1.0, 0.2, 0.1) is None
    assert search(grid, walls, np.zeros((0, 2)), np.eye(3), (1.0, 0.2), ScanMappingConfig()) is None
