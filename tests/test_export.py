"""Occupancy maps on an analytic corridor, and `platoon-slam export` read back by independent
readers: laspy (LAS/LAZ), trimesh (ASCII PLY), evo (KITTI), PIL + YAML (map_server), OctoMap
itself (octomap-python, .bt) and rosbags (MCAP)."""

import numpy as np
import pytest
import trimesh
import yaml
from PIL import Image
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from platoon_slam.cli import app
from platoon_slam.config import validate
from platoon_slam.formats import pointcloud, tum
from platoon_slam.formats.occupancy import octree_nodes, write_map_server, write_octomap
from platoon_slam.outputs.platoon import write_outputs
from platoon_slam.mapping.occupancy import floor_plan, voxel_occupancy
from platoon_slam.mapper import map_recording
from platoon_slam.simulation.run import simulate

from test_mesh import H, W, _corridor_points

octomap = pytest.importorskip("octomap", reason="octomap-python (a test dependency) reads the .bt files")


@pytest.fixture(scope="module")
def corridor():
    """The box corridor (x along it, |y| < W/2, 0 < z < H) scanned from 9 stations."""
    stations = np.column_stack([np.arange(1.0, 9.5, 1.0), np.zeros(9), np.zeros(9)])
    grid = voxel_occupancy(_corridor_points(), stations + [0.12, 0.0, 0.28], voxel=0.1)
    return grid, stations


def test_floor_plan_of_a_corridor_is_free_inside_occupied_at_the_walls_unknown_beyond(corridor, tmp_path):
    grid, stations = corridor
    plan, origin = floor_plan(grid, stations)
    rows, cols = np.indices(plan.shape)
    x, y = origin[0] + (cols + 0.5) * grid.voxel, origin[1] + (rows + 0.5) * grid.voxel
    along = (x > 2) & (x < 8)
    assert (plan[along & (np.abs(y) < W / 2 - 0.2)] == 0).mean() > 0.95
    occupied = plan == 100
    assert (np.abs(np.abs(y[occupied & along]) - W / 2) <= grid.voxel).all()  # only at the walls
    for wall in (W / 2, -W / 2):  # and along both walls, all the way
        at_wall = occupied & along & (np.abs(y - wall) <= grid.voxel)
        assert at_wall.any(axis=0)[along.any(axis=0)].all()
    assert (plan[along & (np.abs(y) > W / 2 + 0.2)] == -1).all()
    pgm, yml = write_map_server(tmp_path / "floor", plan, origin, grid.voxel)
    meta = yaml.safe_load(yml.read_text())
    image = np.array(Image.open(tmp_path / meta["image"]))
    assert image.shape == plan.shape and set(np.unique(image)) <= {0, 205, 254}
    # map_server: row 0 of the image is the top (largest y); origin is the lower-left corner.
    np.testing.assert_array_equal(image[::-1] == 254, plan == 0)
    np.testing.assert_array_equal(image[::-1] == 0, plan == 100)
    assert meta["resolution"] == pytest.approx(grid.voxel) and meta["origin"][:2] == pytest.approx(list(origin))


def test_octomap_reads_the_corridor_as_we_wrote_it(corridor, tmp_path):
    grid, _ = corridor
    path = write_octomap(tmp_path / "map.bt", grid.centres(grid.occupied), grid.centres(grid.free), grid.voxel)
    tree = octomap.OcTree(grid.voxel)
    assert tree.readBinary(str(path).encode())
    _, nodes = octree_nodes(
        *(
            np.floor(c / grid.voxel).astype(np.int64) + 2**15
            for c in (grid.centres(grid.occupied), grid.centres(grid.free))
        )
    )
    assert tree.size() == nodes  # the header's count is the tree OctoMap built

    def state(point):
        node = tree.search(np.asarray(point, float))
        try:
            return tree.isNodeOccupied(node)
        except Exception:  # octomap-python raises on a null node: unknown space
            return None

    assert all(state(p) is True for p in grid.centres(grid.occupied)[::50])
    assert all(state(p) is False for p in grid.centres(grid.free)[::50])
    assert state([5.0, 0.0, H / 2]) is False and state([5.0, W, H / 2]) is None  # inside; beyond the wall


def test_eight_equal_leaves_are_pruned_into_one():
    block = np.argwhere(np.ones((2, 2, 2))) + 2**15  # one aligned 2 x 2 x 2 block of free voxels
    words, nodes = octree_nodes(np.zeros((0, 3), np.int64), block)
    assert nodes == 16 and len(words) == 15  # the root, 14 inner nodes down to the pruned leaf, it
    assert words[-1] == 0b01  # the last inner node: one free child (the pruned block), at index 0


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    recording = folder / "tube.mcap"
    simulate(validate({"seed": 2, "world": {"type": "lava-tube", "length": 10.0}}), recording)
    write_outputs(map_recording(recording), folder / "map")
    result = CliRunner().invoke(app, ["export", str(folder / "map")])
    assert result.exit_code == 0, result.output
    return folder / "map"


def test_exported_point_clouds_are_the_map(exported):
    import laspy

    cloud = pointcloud.read_ply(exported / "map.ply")
    for name in ("map.las", "map.laz"):
        las = laspy.read(exported / name)
        np.testing.assert_allclose(np.column_stack([las.x, las.y, las.z]), cloud, atol=0.0006)
    ascii_ply = trimesh.load(exported / "map_ascii.ply")
    np.testing.assert_allclose(np.asarray(ascii_ply.vertices), cloud, atol=1e-4)


def test_exported_kitti_trajectories_are_the_tum_ones_with_their_stamps(exported):
    from evo.tools import file_interface

    for robot in ("lead", "follower"):
        stamps, poses = tum.read(exported / f"{robot}.tum")
        kitti = file_interface.read_kitti_poses_file(str(exported / f"{robot}.kitti"))
        np.testing.assert_allclose(np.array(kitti.poses_se3), poses, atol=1e-6)
        np.testing.assert_allclose(np.loadtxt(exported / f"{robot}.kitti.times"), stamps, atol=1e-6)


def test_exported_mcap_holds_the_cloud_paths_and_floor_plan(exported):
    cloud = pointcloud.read_ply(exported / "map.ply")
    plan = np.array(Image.open(exported / "floor.pgm"))[::-1]
    with AnyReader([exported / "map.mcap"]) as reader:
        got = {c.topic: reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()}
    points = np.frombuffer(got["/platoon_slam/map"].data.tobytes(), "<f4").reshape(-1, 3)
    np.testing.assert_allclose(points, cloud, atol=1e-6)
    grid = got["/platoon_slam/floor"]
    data = np.asarray(grid.data).reshape(grid.info.height, grid.info.width)
    np.testing.assert_array_equal(data == 100, plan == 0)
    np.testing.assert_array_equal(data == 0, plan == 254)
    for robot in ("lead", "follower"):
        stamps, poses = tum.read(exported / f"{robot}.tum")
        path = got[f"/platoon_slam/{robot}/path"].poses
        assert len(path) == len(poses)
        np.testing.assert_allclose(
            [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path], poses[:, :3, 3], atol=1e-9
        )


def test_export_of_a_folder_without_a_map_names_the_file(tmp_path):
    result = CliRunner().invoke(app, ["export", str(tmp_path)])
    assert result.exit_code == 2 and "not a map folder" in result.output
    (tmp_path / "lead.tum").write_text("")
    result = CliRunner().invoke(app, ["export", str(tmp_path)])
    assert result.exit_code == 2 and "map.ply: not found" in result.output
