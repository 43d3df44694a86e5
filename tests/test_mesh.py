"""The tube mesh and its cross-sections: on a box corridor (analytic) and on a simulated tube
against the world's true surface and the true surface's own sections."""

import numpy as np
import pytest
import trimesh

from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.errors import PlatoonSlamError
from platoon_slam.evaluation import metrics
from platoon_slam.evaluation.report import associate, ground_truth_poses, world_of
from platoon_slam.geometry import se3
from platoon_slam.formats import pointcloud, tum
from platoon_slam.outputs.platoon import write_mesh_outputs, write_outputs
from platoon_slam.mapping.mesh import cross_sections, supported, tube_mesh
from platoon_slam.mapper import map_recording
from platoon_slam.simulation.run import simulate

W, H, L = 2.0, 2.5, 10.0  # corridor width, height, length: x along it, floor at z = 0


def _corridor_points(spacing=0.03, seed=0):
    rng = np.random.default_rng(seed)
    n = int(2 * (W + H) * L / spacing**2)
    x = rng.uniform(0, L, n)
    t = rng.uniform(0, 2 * (W + H), n)  # around the section: floor, left wall, ceiling, right wall
    y = np.select([t < W, t < W + H, t < 2 * W + H], [t - W / 2, np.full(n, W / 2), W / 2 - (t - W - H)], -W / 2)
    z = np.select([t < W, t < W + H, t < 2 * W + H], [np.zeros(n), t - W, np.full(n, H)], H - (t - 2 * W - H))
    return np.column_stack([x, y, z])


def _distance_to_corridor(p):
    return np.abs(np.min(np.column_stack([p[:, 2], H - p[:, 2], W / 2 - p[:, 1], p[:, 1] + W / 2]), axis=1))


def _passes_open3d(mesh: trimesh.Trimesh) -> None:
    """A second implementation's verdict: Open3D's watertightness also needs no triangle to
    cross another (marching cubes' slivers at grid corners once did, unseen by trimesh)."""
    try:
        import open3d as o3d
    except ImportError as err:  # its wheel needs the system's libusb-1.0 (.ci/run installs it)
        pytest.skip(f"open3d cannot be loaded: {err}")
    other = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces))
    # Open3D's is_watertight() is these three; its self-intersection search is the slow part, run once.
    assert len(np.asarray(other.get_self_intersecting_triangles())) == 0
    assert other.is_edge_manifold(allow_boundary_edges=False) and other.is_vertex_manifold()


def test_box_corridor_mesh_is_closed_on_the_walls_and_sections_give_its_size():
    cloud = _corridor_points()
    stations = np.column_stack([np.arange(1.0, 9.5, 1.0), np.zeros(9), np.zeros(9)])
    vertices, faces = tube_mesh(cloud, stations + [0.12, 0.0, 0.28], stations)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0  # closed, normals out of the corridor
    _passes_open3d(mesh)
    on_walls = supported(vertices, cloud)
    assert on_walls.mean() > 0.8  # the rest: caps where the beams end
    middle = on_walls & (vertices[:, 0] > 2) & (vertices[:, 0] < 8)  # away from the caps
    d = _distance_to_corridor(vertices[middle])
    assert np.median(d) < 0.02 and np.percentile(d, 95) < 0.05  # the corners are rounded
    profile = cross_sections(vertices, faces, stations + [0.0, 0.0, 0.5], spacing=1.0)
    middle = profile[1:-1]  # away from the caps
    np.testing.assert_allclose(middle[:, 1], W, atol=0.06)
    np.testing.assert_allclose(middle[:, 2], H, atol=0.06)
    assert mesh.volume == pytest.approx(W * H * (stations[-1, 0] - stations[0, 0]), rel=0.35)  # caps beyond the ends


def test_cross_sections_of_an_analytic_box_are_exact():
    box = trimesh.creation.box(extents=(L, W, H), transform=se3.from_rt(np.eye(3), (L / 2, 0.0, H / 2)))
    path = np.column_stack([np.linspace(1, 9, 9), np.zeros(9), np.full(9, 0.5)])
    profile = cross_sections(box.vertices, box.faces, path, spacing=2.0)
    np.testing.assert_allclose(profile[:, 0], [0, 2, 4, 6, 8])
    np.testing.assert_allclose(profile[:, 1:], [[W, H]] * 5, atol=1e-9)


def test_too_little_to_mesh_is_a_clear_error():
    with pytest.raises(PlatoonSlamError, match="a mesh needs a map"):
        tube_mesh(np.zeros((10, 3)), np.zeros((3, 3)))


@pytest.mark.slow
def test_simulated_tube_mesh_against_the_true_surface(tmp_path):
    bag = tmp_path / "tube.mcap"
    simulate(validate({"seed": 2, "world": {"type": "lava-tube", "length": 12.0}}), bag)
    out = tmp_path / "map"
    write_outputs(map_recording(bag, MappingConfig()), out)
    paths = write_mesh_outputs(out)
    for name in ("mesh.ply", "mesh.obj", "mesh.stl", "cross_sections.csv", "cross_sections.png", "cross_sections.svg"):
        assert (out / name).is_file() and name in {p.name for p in paths.values()}, name  # written and listed
    mesh = trimesh.load(out / "mesh.ply", process=False)
    assert mesh.is_watertight
    _passes_open3d(mesh)
    stamps, est = tum.read(out / "lead.tum")
    with Recording(bag) as rec:
        world = world_of(rec)
        gt = associate(stamps, *ground_truth_poses(rec, "lead"))
    placed = se3.transform_points(metrics.start_anchor(est, gt), mesh.vertices)
    on_map = supported(mesh.vertices, pointcloud.read_ply(out / "map.ply"))
    d = metrics.Surface(world.mesh).nearest(placed[on_map])[0]
    assert on_map.mean() > 0.85 and np.median(d) < 0.06 and np.percentile(d, 95) < 0.25
    ours = np.loadtxt(paths["sections_csv"], delimiter=",", skiprows=1)
    truth = cross_sections(world.mesh.vertices, world.mesh.faces, gt[:, :3, 3] + [0.0, 0.0, 0.5])
    n = min(len(ours), len(truth))
    assert np.nanmedian(np.abs(ours[:n, 1] - truth[:n, 1])) < 0.10  # width
    assert np.nanmedian(np.abs(ours[:n, 2] - truth[:n, 2])) < 0.10  # height
