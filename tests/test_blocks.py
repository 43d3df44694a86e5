"""The graph's block map (mapping/blocks.py) against a known scene: sweeps cut from one point
set at known poses."""

import numpy as np
from scipy.spatial import cKDTree

from platoon_slam.config import ICPConfig
from platoon_slam.geometry import se2, se3
from platoon_slam.mapping.blocks import SLICE_VOXEL, BlockMap
from platoon_slam.geometry.se3 import planar
from platoon_slam.registration.icp2d import icp2d
from platoon_slam.mapping.point_map import voxel_downsample
from platoon_slam.mapper import CycleEstimate, CycleMeasurements, CyclePoses
from platoon_slam.registration.icp3d import Registration3D

VOXEL = 0.05
SLICE_HEIGHT, BAND = 1.0, 0.1  # the horizontal slice: points this high, within the band


def _estimate(T3_world_lead: np.ndarray, reg3d=None, reg3d_used: bool = False) -> CycleEstimate:
    """A cycle at a lead pose, with its registration to the previous one."""
    poses = CyclePoses(np.eye(3), np.eye(3), 0.0)
    poses.set3(T3_world_lead, T3_world_lead)
    return CycleEstimate(0, 0.0, poses, CycleMeasurements(reg3d=reg3d, reg3d_used=reg3d_used))


def _corridor(rng) -> np.ndarray:
    """Two walls and a floor of a 20 m corridor, densely sampled."""
    n = 60_000
    x = rng.uniform(0, 20, n)
    side = rng.integers(0, 3, n)
    y = np.where(side == 0, -1.5, np.where(side == 1, 1.5, rng.uniform(-1.5, 1.5, n)))
    z = np.where(side == 2, 0.0, rng.uniform(0, 2.5, n))
    return np.column_stack([x, y, z])


def _sweeps(world: np.ndarray, poses: list) -> list:
    """Each pose's view: the world within 4 m, in that pose's frame."""
    return [
        se3.transform_points(se3.inverse(T), world[np.linalg.norm(world[:, :2] - T[:2, 3], axis=1) < 4.0])
        for T in poses
    ]


def _slices(world: np.ndarray, poses: list) -> list:
    """Each pose's horizontal slice: the walls at the slice height within 4 m, (M,2) in the
    pose's heading frame (its position and yaw; the levelled sweep's frame)."""
    level = world[np.abs(world[:, 2] - SLICE_HEIGHT) < BAND]
    return [
        se2.transform_points(se2.inverse(planar(T)), level[np.linalg.norm(level[:, :2] - T[:2, 3], axis=1) < 4.0, :2])
        for T in poses
    ]


def _blocks(sweeps: list, poses: list, size: int, slices: list | None = None) -> BlockMap:
    blocks, estimates = BlockMap(VOXEL, size), []
    slices = slices or [np.zeros((0, 2))] * len(sweeps)
    for k, (cloud, T) in enumerate(zip(sweeps, poses)):
        blocks.add(k, voxel_downsample(cloud, VOXEL), slices[k])
        estimates.append(_estimate(T))
        if blocks.ready():
            blocks.close(estimates)
            estimates = []
    blocks.close(estimates)
    return blocks


def test_blocks_at_the_true_poses_give_the_scene_and_each_cycle_sees_its_block_in_its_frame():
    rng = np.random.default_rng(0)
    world = _corridor(rng)
    poses = [se3.from_xyz_rpy(2.0 + 1.0 * k, 0.1 * np.sin(k), 0.0, 0.0, 0.0, 0.05 * k) for k in range(12)]
    blocks = _blocks(_sweeps(world, poses), poses, size=5)
    assert [b.members for b in blocks.blocks] == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9], [10, 11]]
    mapped = blocks.map(poses)
    seen = world[np.any([np.linalg.norm(world[:, :2] - T[:2, 3], axis=1) < 4.0 for T in poses], axis=0)]
    d, _ = cKDTree(seen).query(mapped)
    assert d.max() < VOXEL  # every map point lies on the scene (a voxel's mean of its points)
    d, _ = cKDTree(mapped).query(seen)
    assert np.percentile(d, 99) < VOXEL  # and the scene is covered
    for k in (3, 7, 11):  # a member's view of its block is the block at the anchor's pose
        block = blocks.blocks[k // 5]
        expected = se3.transform_points(poses[block.anchor], block.points.astype(np.float64))
        np.testing.assert_allclose(se3.transform_points(poses[k], blocks.cloud_in(k)), expected, atol=1e-5)


def _recessed_walls(spacing: float = 0.002) -> np.ndarray:
    """(N,2) a corridor's walls at the slice height, y = +-1.5 m, with a door recess 0.9 m wide
    and 0.3 m deep every 3 m (what fixes a slice's position along the axis), sampled densely
    with 5 mm noise across the wall, as a slice's several scan lines hit it."""
    rng = np.random.default_rng(4)
    pts = []
    for side in (-1.0, 1.0):
        for start in np.arange(0.0, 30.0, 3.0):
            x = np.arange(start, start + 2.1, spacing)  # wall, then the recess
            pts += [np.column_stack([x, np.full_like(x, 1.5 * side)])]
            x = np.arange(start + 2.1, start + 3.0, spacing)
            pts += [np.column_stack([x, np.full_like(x, 1.8 * side)])]
            y = np.arange(1.5, 1.8, spacing) * side
            pts += [
                np.column_stack([np.full_like(y, start + 2.1), y]),
                np.column_stack([np.full_like(y, start + 3.0), y]),
            ]
    walls = np.vstack(pts)
    return walls, walls + rng.normal(0.0, 0.005, walls.shape)


def test_each_cycle_keeps_its_slice_thinned_and_closures_register_it_as_well_as_the_whole():
    """A slice is kept in its own heading frame, one point per 2 cm cell, on the walls; two
    cycles' thinned slices register to their true relative pose as closely as the whole ones."""
    walls, seen = _recessed_walls()
    truth = [se3.from_xyz_rpy(4.0 + 0.85 * k, 0.1 * np.sin(k), 0.0, 0.05, -0.04, 0.02 * k) for k in range(7)]
    slices = [
        se2.transform_points(se2.inverse(planar(T)), seen[np.linalg.norm(seen - T[:2, 3], axis=1) < 4.0]) for T in truth
    ]
    blocks = _blocks([np.zeros((0, 3))] * 7, truth, size=5, slices=slices)
    for k in (2, 6):  # in a closed block and in the open one
        kept = blocks.slice_in(k)
        d, _ = cKDTree(walls).query(se2.transform_points(planar(truth[k]), kept))
        raw, _ = cKDTree(walls).query(se2.transform_points(planar(truth[k]), slices[k]))
        # On the walls: a cell's mean of noisy returns is nearer than they are (but at corners)
        assert np.median(d) < np.median(raw) and np.percentile(d, 99) < SLICE_VOXEL
        d, _ = cKDTree(kept).query(slices[k])
        assert d.max() < SLICE_VOXEL  # covering every return
        assert len(kept) < 0.2 * len(slices[k])
    assert blocks.blocks[0].slices[0].dtype == np.float32
    true_step = planar(se3.inverse(truth[0]) @ truth[3])  # 2.5 m apart (closures: within 2 m)
    seed = true_step @ se2.from_xytheta(0.08, -0.03, np.radians(1.0))
    errors = []
    for source, target in ((slices[3], slices[0]), (blocks.slice_in(3), blocks.slice_in(0))):
        res = icp2d(source, target, seed, ICPConfig())
        errors.append(se2.to_xytheta(se2.inverse(true_step) @ res.T))
    whole, thinned = errors
    assert np.hypot(*thinned[:2]) < 0.01 and abs(thinned[2]) < np.radians(0.1)
    assert np.hypot(*thinned[:2]) < np.hypot(*whole[:2]) + 0.001


def test_memory_grows_with_the_surface_not_with_the_sweeps():
    """A robot standing still for 20 cycles adds no map points after the first sweep's, and a
    thinned slice (3 kB on the hallway, a tenth of the whole) a cycle."""
    rng = np.random.default_rng(1)
    world = _corridor(rng)
    T = se3.from_xyz_rpy(10.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    sweep, slice_ = _sweeps(world, [T])[0], _slices(world, [T])[0]
    blocks = _blocks([sweep] * 20, [T] * 20, size=20, slices=[slice_] * 20)
    assert len(blocks.blocks) == 1
    assert len(blocks.blocks[0].points) == len(voxel_downsample(sweep, VOXEL))
    assert blocks.blocks[0].points.dtype == np.float32
    assert [len(s) for s in blocks.blocks[0].slices] == [len(voxel_downsample(slice_, SLICE_VOXEL))] * 20


def test_a_moved_anchor_moves_its_block_rigidly_and_registered_steps_place_the_members():
    rng = np.random.default_rng(2)
    world = _corridor(rng)
    poses = [se3.from_xyz_rpy(3.0 + 0.8 * k, 0.0, 0.0, 0.0, 0.0, 0.0) for k in range(4)]
    # The estimates are wrong from cycle 2 on (a slip), but the registration got its step right.
    wrong = [
        poses[0],
        poses[1],
        poses[2] @ se3.from_xyz_rpy(1.5, 0.5, 0.0, 0.0, 0.0, 0.0),
        poses[3] @ se3.from_xyz_rpy(1.5, 0.5, 0.0, 0.0, 0.0, 0.0),
    ]

    blocks, estimates = BlockMap(VOXEL, 4), []
    for k, cloud in enumerate(_sweeps(world, poses)):
        blocks.add(k, voxel_downsample(cloud, VOXEL), np.zeros((0, 2)))
        step = (
            Registration3D(se3.inverse(poses[k - 1]) @ poses[k], True, 5, 0.01, 500, 0.9, np.eye(6)) if k == 2 else None
        )
        estimates.append(_estimate(wrong[k], step, step is not None))
    blocks.close(estimates)
    np.testing.assert_allclose(blocks.blocks[0].T_anchor_member[3], se3.inverse(poses[0]) @ poses[3], atol=1e-12)
    shift = se3.from_xyz_rpy(0.3, -0.2, 0.1, 0.0, 0.0, 0.2)
    moved = blocks.map([shift @ poses[0]] + poses[1:])
    d, _ = cKDTree(se3.transform_points(shift, blocks.map(poses))).query(moved)
    assert d.max() < VOXEL  # the same points, moved together (up to the map's voxel grid)
    d, _ = cKDTree(world).query(blocks.map(poses))
    assert d.max() < VOXEL  # the registered step put the slipped sweeps where they belong
