"""The graph's block map (mapping/blocks.py) against a known scene: sweeps cut from one point
set at known poses."""

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from platoon_slam.geometry import se2, se3
from platoon_slam.mapping.blocks import SLICE_VOXEL, BlockMap
from platoon_slam.platoon.measurement import planar
from platoon_slam.mapping.point_map import voxel_downsample

VOXEL = 0.05
SLICE_HEIGHT, BAND = 1.0, 0.1  # the horizontal slice: points this high, within the band


@dataclass
class _Estimate:  # what BlockMap.close reads of a CycleEstimate
    T3_world_lead: np.ndarray
    reg3d: Optional[object] = None
    reg3d_used: bool = False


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
    return [se3.transform_points(se3.inverse(T), world[np.linalg.norm(world[:, :2] - T[:2, 3], axis=1) < 4.0])
            for T in poses]


def _slices(world: np.ndarray, poses: list) -> list:
    """Each pose's horizontal slice: the walls at the slice height within 4 m, (M,2) in the
    pose's heading frame (its position and yaw; the levelled sweep's frame)."""
    level = world[np.abs(world[:, 2] - SLICE_HEIGHT) < BAND]
    return [se2.transform_points(se2.inverse(planar(T)), level[np.linalg.norm(level[:, :2] - T[:2, 3], axis=1) < 4.0,
                                                                 :2]).astype(np.float32) for T in poses]


def _blocks(sweeps: list, poses: list, size: int, slices: Optional[list] = None) -> BlockMap:
    blocks, estimates = BlockMap(VOXEL, size), []
    slices = slices or [np.zeros((0, 2), np.float32)] * len(sweeps)
    for k, (cloud, T) in enumerate(zip(sweeps, poses)):
        blocks.add(k, voxel_downsample(cloud, VOXEL), slices[k])
        estimates.append(_Estimate(T))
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


def test_each_cycle_sees_its_blocks_slice_in_its_heading_frame_though_the_robots_tilt():
    """The merged slice, seen from any member and placed at that member's heading frame, lies
    on the scene's walls at the slice height and covers what the members saw; the anchor and
    members roll and pitch (the slices are levelled: only position and heading relate them)."""
    rng = np.random.default_rng(3)
    world = _corridor(rng)
    poses = [se3.from_xyz_rpy(2.0 + 0.9 * k, 0.2 * np.cos(k), 0.1 * k, 0.1 * np.cos(k), 0.15 - 0.02 * k, 0.1 * k)
             for k in range(8)]
    blocks = _blocks(_sweeps(world, poses), poses, size=5, slices=_slices(world, poses))
    level = world[np.abs(world[:, 2] - SLICE_HEIGHT) < BAND][:, :2]
    for k in (0, 3, 4, 6):
        seen = se2.transform_points(planar(poses[k]), blocks.slice_in(k))
        d, _ = cKDTree(level).query(seen)
        assert d.max() < SLICE_VOXEL  # on the walls (a cell's mean of points on them)
        members = blocks.blocks[k // 5].members
        saw = np.vstack([se2.transform_points(planar(poses[m]), s) for m, s in zip(members, _slices(world, poses)[members[0]:members[-1] + 1])])
        d, _ = cKDTree(seen).query(saw)
        assert np.percentile(d, 99) < SLICE_VOXEL  # and covers what its members saw
    assert blocks.blocks[0].slice_points.dtype == np.float32
    assert len(blocks.blocks[0].slice_points) < 0.5 * sum(len(s) for s in _slices(world, poses)[:5])  # merged


def test_memory_grows_with_the_surface_not_with_the_sweeps():
    """A robot standing still for 20 cycles adds no points after the first sweep's."""
    rng = np.random.default_rng(1)
    world = _corridor(rng)
    T = se3.from_xyz_rpy(10.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    sweep, slice_ = _sweeps(world, [T])[0], _slices(world, [T])[0]
    blocks = _blocks([sweep] * 20, [T] * 20, size=20, slices=[slice_] * 20)
    assert len(blocks.blocks) == 1
    assert len(blocks.blocks[0].points) == len(voxel_downsample(sweep, VOXEL))
    assert len(blocks.blocks[0].slice_points) == len(voxel_downsample(slice_.astype(np.float64), SLICE_VOXEL))
    assert blocks.blocks[0].points.dtype == np.float32


def test_a_moved_anchor_moves_its_block_rigidly_and_registered_steps_place_the_members():
    rng = np.random.default_rng(2)
    world = _corridor(rng)
    poses = [se3.from_xyz_rpy(3.0 + 0.8 * k, 0.0, 0.0, 0.0, 0.0, 0.0) for k in range(4)]
    # The estimates are wrong from cycle 2 on (a slip), but the registration got its step right.
    wrong = [poses[0], poses[1], poses[2] @ se3.from_xyz_rpy(1.5, 0.5, 0.0, 0.0, 0.0, 0.0),
             poses[3] @ se3.from_xyz_rpy(1.5, 0.5, 0.0, 0.0, 0.0, 0.0)]

    @dataclass
    class _Registration:
        T: np.ndarray

    blocks, estimates = BlockMap(VOXEL, 4), []
    for k, cloud in enumerate(_sweeps(world, poses)):
        blocks.add(k, voxel_downsample(cloud, VOXEL), np.zeros((0, 2), np.float32))
        step = _Registration(se3.inverse(poses[k - 1]) @ poses[k]) if k == 2 else None
        estimates.append(_Estimate(wrong[k], step, step is not None))
    blocks.close(estimates)
    np.testing.assert_allclose(blocks.blocks[0].T_anchor_member[3], se3.inverse(poses[0]) @ poses[3], atol=1e-12)
    shift = se3.from_xyz_rpy(0.3, -0.2, 0.1, 0.0, 0.0, 0.2)
    moved = blocks.map([shift @ poses[0]] + poses[1:])
    d, _ = cKDTree(se3.transform_points(shift, blocks.map(poses))).query(moved)
    assert d.max() < VOXEL  # the same points, moved together (up to the map's voxel grid)
    d, _ = cKDTree(world).query(blocks.map(poses))
    assert d.max() < VOXEL  # the registered step put the slipped sweeps where they belong
