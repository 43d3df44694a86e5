"""Our ATE / RPE agree with evo's (a test-only, GPL dependency) on the same TUM files."""

import numpy as np
import pytest

from platoon_slam.evaluation import metrics
from platoon_slam.geometry import se3
from platoon_slam.formats import tum

evo_core = pytest.importorskip("evo.core", reason="evo (test extra) not installed")


def _trajectories():
    rng = np.random.default_rng(5)
    gt, est = [np.eye(4)], [np.eye(4)]
    for _ in range(120):
        step = se3.exp(np.concatenate([[0.3, 0.02 * rng.normal(), 0.01 * rng.normal()], [0, 0, 0.05 * rng.normal()]]))
        noise = se3.exp(np.concatenate([0.01 * rng.normal(size=3), 0.004 * rng.normal(size=3)]))
        gt.append(gt[-1] @ step)
        est.append(est[-1] @ step @ noise)
    T = se3.from_xyz_rpy(3, -2, 0.5, 0, 0, 0.7)  # a different frame for the estimate
    return np.array(gt), np.einsum("ij,njk->nik", T, np.array(est))


def test_ate_and_rpe_match_evo(tmp_path):
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.tools import file_interface

    gt, est = _trajectories()
    stamps = np.arange(len(gt)) * 1.0
    tum.write(tmp_path / "gt.tum", stamps, gt)
    tum.write(tmp_path / "est.tum", stamps, est)
    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    ref, traj = sync.associate_trajectories(ref, traj)
    traj.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    _, ours_est = tum.read(tmp_path / "est.tum")
    _, ours_gt = tum.read(tmp_path / "gt.tum")
    assert metrics.ate_rmse(ours_est, ours_gt) == pytest.approx(
        ape.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-6
    )

    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    rpe = evo_metrics.RPE(
        evo_metrics.PoseRelation.translation_part, delta=1.0, delta_unit=evo_metrics.Unit.meters, all_pairs=False
    )
    rpe.process_data((ref, traj))
    ours = metrics.rpe_translation(ours_est, ours_gt, 1.0)
    assert len(ours) == len(rpe.error)
    np.testing.assert_allclose(ours, rpe.error, rtol=1e-6, atol=1e-9)


def test_length_along_a_bent_path():
    # An L-shaped path (6 m then 4 m) and map points spanning 1 m before to 0.5 m after it.
    path = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0]])
    along = np.linspace(-1.0, 10.5, 2000)
    xy = np.where(
        along[:, None] < 6.0,
        np.column_stack([along, np.zeros_like(along)]),
        np.column_stack([np.full_like(along, 6.0), along - 6.0]),
    )
    side = np.random.default_rng(2).uniform(-1.0, 1.0, len(along))
    normal = np.where(along[:, None] < 6.0, [[0.0, 1.0]], [[-1.0, 0.0]])
    pts = np.column_stack([xy + side[:, None] * normal, np.zeros(len(along))])
    assert metrics.length_along_path(pts, path) == pytest.approx(11.5, abs=0.05)


def test_point_to_surface_distance_is_exact():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=2.0)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(1.7, 2.3, len(d))
    got = metrics.Surface(sphere).nearest(d * r[:, None])[0]
    # The 20480-face sphere lies within 1 mm of the true one.
    np.testing.assert_allclose(got, np.abs(r - 2.0), atol=1e-3)
    box = trimesh.creation.box(extents=(20, 20, 20))  # 12 huge triangles: split before searching
    pts = np.array([[0.0, 0.0, 9.9], [9.95, 3.0, -2.0], [0.0, 0.0, 10.2]])
    np.testing.assert_allclose(metrics.Surface(box).nearest(pts)[0], [0.1, 0.05, 0.2], atol=1e-9)


def test_rectangle_sides_of_the_true_hallway():
    """The paper's rectangle measure on the true hallway surface gives its design sides, also
    with the map turned a little (as a drifted map is)."""
    from platoon_slam.config import HallwayWorld
    from platoon_slam.geometry import se3
    from platoon_slam.simulation.worlds import build_world

    world = build_world(HallwayWorld(), 0)
    from scipy.spatial import cKDTree

    points = world.mesh.sample(400000)
    near, _ = cKDTree(world.centreline[:, :2]).query(points[:, :2])
    points = points[near < 1.22]  # the faces the corridor sees (not the walls' outsides)
    for turn in (0.0, 1.5):
        sides = metrics.rectangle_sides(
            se3.transform_points(se3.from_xyz_rpy(3, -2, 0, 0, 0, np.radians(turn)), points)
        )
        np.testing.assert_allclose(sides, (21.96, 17.86), atol=0.01)


def test_closest_points_lie_on_the_surface_at_their_distance():
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    pts = np.random.default_rng(3).uniform(-1.5, 1.5, (500, 3))
    d, closest, _ = metrics.Surface(box).nearest(pts)
    np.testing.assert_allclose(np.linalg.norm(pts - closest, axis=1), d, atol=1e-12)
    np.testing.assert_allclose(metrics.Surface(box).nearest(closest)[0], 0.0, atol=1e-9)


def test_align_to_surface_undoes_a_rigid_displacement():
    import math

    import trimesh

    # Points on an asymmetric box's faces, moved by 3 degrees and 8 cm: the fit finds the inverse.
    half = np.array([1.5, 1.0, 0.5])
    box = trimesh.creation.box(extents=2 * half)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-half, half, (20000, 3))
    axis = rng.integers(0, 3, len(pts))
    pts[np.arange(len(pts)), axis] = half[axis] * rng.choice([-1.0, 1.0], len(pts))
    moved_by = se3.from_xyz_rpy(0.05, -0.06, 0.02, math.radians(1.0), math.radians(-2.0), math.radians(3.0))
    moved = se3.transform_points(moved_by, pts)
    surface = metrics.Surface(box)
    assert np.median(surface.nearest(moved)[0]) > 0.01
    fitted = metrics.align_to_surface(moved, surface)
    np.testing.assert_allclose(fitted @ moved_by, np.eye(4), atol=1e-4)
    assert np.median(surface.nearest(se3.transform_points(fitted, moved))[0]) < 1e-4


def test_align_to_surface_never_reports_a_fit_worse_than_none():
    import trimesh

    box = trimesh.creation.box(extents=(3.0, 2.0, 1.0))
    surface = metrics.Surface(box)
    garbage = np.random.default_rng(2).uniform(-40.0, 40.0, (3000, 3))  # a failed map, far off
    fitted = metrics.align_to_surface(garbage, surface)
    before = np.median(surface.nearest(garbage)[0])
    assert np.median(surface.nearest(se3.transform_points(fitted, garbage))[0]) <= before


def test_coverage_is_the_share_of_the_reachable_surface_mapped():
    import trimesh

    floor = trimesh.creation.box(extents=(20.0, 20.0, 0.01))  # its top face at z = 0.005
    path = np.array([[x, 0.0, 1.0] for x in np.linspace(-10.0, 10.0, 201)])
    grid = np.stack(np.meshgrid(np.arange(-10, 10, 0.02), np.arange(-10, 10, 0.02)), -1).reshape(-1, 2)
    half = grid[grid[:, 1] > 0]  # every 2 cm over half the top face
    mapped = np.column_stack([half, np.full(len(half), 0.005)])
    # Within 2 m of the path: the top strip |y| < ~1.7 m (the box's bottom is as far again), half of it mapped.
    share = metrics.coverage(floor, mapped, path, reach=2.0)
    assert share == pytest.approx(0.5, abs=0.02)
    assert metrics.coverage(floor, mapped + [0.0, 0.0, 0.2], path, reach=2.0) == 0.0  # 20 cm off: none within 5 cm
    everything = np.column_stack([grid, np.full(len(grid), 0.005)])
    assert metrics.coverage(floor, everything, path, reach=1.0) == pytest.approx(1.0, abs=0.01)
