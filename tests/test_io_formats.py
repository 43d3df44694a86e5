"""File formats: round trips and malformed input."""

import numpy as np
import pytest

from platoon_slam.errors import PlatoonSlamError
from platoon_slam.geometry import se2, se3
from platoon_slam.formats import pointcloud, tum


def test_tum_round_trip_se3_and_se2(tmp_path):
    rng = np.random.default_rng(0)
    poses = np.array([se3.exp(rng.normal(size=6)) for _ in range(20)])
    stamps = 1_767_225_600.0 + np.arange(20) * 0.5
    tum.write(tmp_path / "a.tum", stamps, poses)
    s, p = tum.read(tmp_path / "a.tum")
    np.testing.assert_allclose(s, stamps, atol=1e-6)
    np.testing.assert_allclose(p, poses, atol=1e-6)
    planar = np.array([se2.from_xytheta(1.0, 2.0, 0.3)])
    tum.write(tmp_path / "b.tum", [5.0], planar)
    _, p = tum.read(tmp_path / "b.tum")
    np.testing.assert_allclose(p[0], se3.from_xyz_rpy(1.0, 2.0, 0.0, 0.0, 0.0, 0.3), atol=1e-8)


def test_tum_malformed(tmp_path):
    bad = tmp_path / "bad.tum"
    bad.write_text("# header\n1.0 2 3 4 0 0 0 1\n2.0 2 3\n")
    with pytest.raises(PlatoonSlamError, match=r"bad.tum:3: expected 8 fields"):
        tum.read(bad)
    bad.write_text("1.0 2 3 4 0 0 0 x\n")
    with pytest.raises(PlatoonSlamError, match="not a number"):
        tum.read(bad)


def test_point_clouds_round_trip(tmp_path):
    pts = np.random.default_rng(1).normal(size=(1000, 3)) * 10
    pointcloud.write_ply(tmp_path / "m.ply", pts)
    pointcloud.write_pcd(tmp_path / "m.pcd", pts)
    np.testing.assert_allclose(pointcloud.read_ply(tmp_path / "m.ply"), pts, atol=1e-5 * 30)
    np.testing.assert_allclose(pointcloud.read_pcd(tmp_path / "m.pcd"), pts, atol=1e-5 * 30)
    # Other tools read our PLY: trimesh parses it independently.
    import trimesh

    cloud = trimesh.load(tmp_path / "m.ply")
    np.testing.assert_allclose(np.asarray(cloud.vertices), pts, atol=1e-4)


def test_point_cloud_malformed(tmp_path):
    (tmp_path / "t.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\nend_header\n")
    with pytest.raises(PlatoonSlamError, match="binary little-endian"):
        pointcloud.read_ply(tmp_path / "t.ply")
    pointcloud.write_pcd(tmp_path / "s.pcd", np.zeros((10, 3)))
    (tmp_path / "s.pcd").write_bytes((tmp_path / "s.pcd").read_bytes()[:-20])
    with pytest.raises(PlatoonSlamError, match="promises 10 points"):
        pointcloud.read_pcd(tmp_path / "s.pcd")
