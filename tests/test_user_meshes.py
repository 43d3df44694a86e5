"""`simulate mesh` on meshes made outside the world generators (tests/outside_meshes.py): the
start and path are found in any closed tube, whatever its bounds, normals or units, and the room
the robots need is their platform's, so a lower robot passes a lower crawlway."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from typer.testing import CliRunner

from outside_meshes import random_tube, swept_tube
from platoon_slam.cli import app
from platoon_slam.config import MeshWorld, PanelConfig, PlatformConfig, robot_passage, validate
from platoon_slam.simulation.worlds import build_world

S = np.linspace(0.0, 30.0, 121)
BEND = np.column_stack([12 * np.cos(S / 30 * np.pi), 12 * np.sin(S / 30 * np.pi), 0 * S])  # bounds' centre outside
WINDING = np.column_stack([S, 3 * np.sin(S / 6), 0.05 * S + 0.3 * np.sin(S / 4)])  # climbs 1.5 m, bends both ways
BOULDERS = [(8.0, 3 * np.sin(8 / 6) + 0.7, 0.5, 0.4), (20.0, 3 * np.sin(20 / 6) - 0.7, 1.2, 0.45)]


def _length(line):
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())


def _mesh_file(tmp_path, name, line, widths, heights, boulders=(), inward=False, scale=1.0):
    mesh = swept_tube(line, widths, heights, boulders)
    if inward:
        mesh.invert()  # normals into the tube, as a scanned cave's often face
    mesh.apply_scale(scale)
    path = tmp_path / f"{name}.ply"
    mesh.export(path)
    return path


CASES = {
    "bend": dict(line=BEND, widths=2.5 + 0 * S, heights=2.0 + 0 * S),
    "bend, normals inward": dict(line=BEND, widths=2.5 + 0 * S, heights=2.0 + 0 * S, inward=True),
    "bend, in centimetres": dict(line=BEND, widths=2.5 + 0 * S, heights=2.0 + 0 * S, scale=100.0),
    "winding, 2-4 m wide, 0.8-3 m high, boulders": dict(
        line=WINDING, widths=3 + np.sin(S / 5), heights=1.9 + 1.1 * np.cos(S / 4), boulders=BOULDERS
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_the_path_is_found_along_any_closed_tube(tmp_path, case):
    spec = CASES[case]
    path = _mesh_file(tmp_path, "tube", **spec)
    world = build_world(MeshWorld(path=path, scale=0.01 if spec.get("scale") else 1.0), seed=0)
    line = spec["line"]
    assert world.length > 0.8 * _length(line)  # nearly end to end
    dist, nearest = cKDTree(line[:, :2]).query(world.centreline[:, :2])
    assert np.percentile(dist, 95) < 0.5  # along the middle, not the walls (nor the outer roof)
    np.testing.assert_allclose(world.centreline[:, 2], line[nearest, 2], atol=0.12)  # on the floor
    for x, y, _, r in spec.get("boulders", ()):
        assert np.hypot(world.centreline[:, 0] - x, world.centreline[:, 1] - y).min() > r  # round them


@pytest.mark.parametrize("roughness", [0.0, 0.05])
def test_the_benchmarks_random_tubes_are_closed_and_passable(tmp_path, roughness):
    """bench_long_runs' outside tubes: closed, and the robots' path found nearly end to end."""
    mesh = random_tube(40.0, seed=3, roughness=roughness)
    assert mesh.is_watertight
    path = tmp_path / "random.ply"
    mesh.export(path)
    world = build_world(MeshWorld(path=path), seed=0)
    assert world.length > 0.8 * 40.0


def test_simulate_runs_on_a_tube_made_elsewhere(tmp_path):
    path = _mesh_file(tmp_path, "bend", BEND, 2.5 + 0 * S, 2.0 + 0 * S)
    res = CliRunner().invoke(
        app, ["simulate", "mesh", "--mesh", str(path), "--cycles", "2", "--out", str(tmp_path / "b.mcap")]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "b.mcap").stat().st_size > 0


def test_the_room_a_robot_needs_is_its_platforms():
    # Default robots: the lead's panel top (0.28 + 0.30 / 2) is the highest part, the laser's
    # head (0.28 + 0.05) next; 8 cm of margin above and beside (0.538 m wide).
    height, half_width = robot_passage(PlatformConfig(), PanelConfig())
    assert height == pytest.approx(0.43 + 0.08) and half_width == pytest.approx(0.269 + 0.08)
    low = validate(_low_robot({"type": "mesh", "path": "x.ply"}))
    assert low.world.passage_height == pytest.approx(0.20 + 0.08)  # laser head and panel top at 0.20 m
    given = validate(_low_robot({"type": "mesh", "path": "x.ply", "passage_height": 0.9}))
    assert given.world.passage_height == 0.9  # set by hand, kept


def _low_robot(world: dict) -> dict:
    return {
        "world": world,
        "platform": {"body_height": 0.12, "width": 0.4, "laser_mount": [0.1, 0.0, 0.15]},
        "panel": {"centre_height": 0.15, "height": 0.10},
    }


def test_a_lower_robot_passes_a_lower_crawlway(tmp_path):
    line = np.column_stack([S, 0 * S, 0 * S])
    heights = 2.2 - (2.2 - 0.42) * np.exp(-(((S - 15.0) / 1.5) ** 2))  # 0.42 m high at 15 m
    path = _mesh_file(tmp_path, "crawl", line, 3.0 + 0 * S, heights)
    default = build_world(validate({"world": {"type": "mesh", "path": str(path)}}).world, seed=0)
    assert default.length < 15.0  # the crawlway stops the default robots (0.51 m of room): one side
    low = build_world(validate(_low_robot({"type": "mesh", "path": str(path)})).world, seed=0)
    assert low.length > 0.85 * 30.0 and np.ptp(low.centreline[:, 0]) > 25.0  # through it


def test_a_loop_corridor_of_solid_boxes_beats_the_wider_room_it_encloses(tmp_path):
    # The hallway exported: floor and ceiling slabs and wall boxes. The room inside the loop is
    # wider (19 x 15 m) than the 2 m corridor round it, but the corridor is the longer drive.
    from platoon_slam.config import HallwayWorld

    hall = build_world(HallwayWorld(), seed=0)
    hall.mesh.export(tmp_path / "hall.stl")
    world = build_world(MeshWorld(path=tmp_path / "hall.stl"), seed=0)
    assert world.length > 0.45 * hall.length  # half the loop: its longest geodesic
    dist, _ = cKDTree(hall.centreline[:, :2]).query(world.centreline[:, :2])
    assert np.percentile(dist, 95) < 0.5
