"""3DTK scans read into our frame, and the stop-and-go 3D mode on a synthetic scanned yard
(known poses) and on the real hannover1 scans' contents."""

import math
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from platoon_slam.datasets import threedtk
from platoon_slam.errors import RecordingError
from platoon_slam.geometry import rotations, se3
from platoon_slam.modes.stop_and_go import map_scans

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
needs_data = pytest.mark.skipif(not (SHARED / "scans3d").is_dir(), reason=f"3D scans not found in {SHARED / 'scans3d'}")


def test_3dtk_euler_angles_are_rx_ry_rz_composed_intrinsically():
    angles = (0.3, -0.5, 0.8)
    np.testing.assert_allclose(
        threedtk.euler_to_matrix(*angles), Rotation.from_euler("XYZ", angles).as_matrix(), atol=1e-12
    )


def _yard(rng, n=60_000) -> np.ndarray:
    """A 30 x 20 m yard in our frame: the ground, four walls 4 m high, two sheds and a mast."""
    parts = [np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-10, 10, n), np.zeros(n)])]
    for x0, y0, x1, y1 in [
        (-15, -10, 15, -10),
        (15, -10, 15, 10),
        (15, 10, -15, 10),
        (-15, 10, -15, -10),
        (-5, -3, -2, -3),
        (-2, -3, -2, 1),
        (6, 4, 9, 5),
    ]:
        t, z = rng.uniform(0, 1, n // 4), rng.uniform(0, 4, n // 4)
        parts.append(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0), z]))
    parts.append(
        np.column_stack(
            [np.full(2000, 3.0) + rng.normal(0, 0.05, 2000), rng.normal(0, 0.05, 2000), rng.uniform(0, 8, 2000)]
        )
    )
    return np.vstack(parts)


def _write_scans(folder: Path, truth: list[np.ndarray], initial: list[np.ndarray], rng) -> None:
    """Each scan sees the yard within 12 m, in its own frame, written as 3DTK would (cm, y up,
    left-handed) with ``initial`` as its .pose."""
    folder.mkdir(parents=True, exist_ok=True)
    world = _yard(rng)
    for k, (T, T0) in enumerate(zip(truth, initial)):
        local = se3.transform_points(se3.inverse(T), world)
        local = local[np.linalg.norm(local[:, :2], axis=1) < 12.0]
        local = local + rng.normal(0, 0.01, local.shape)  # 1 cm range noise
        np.savetxt(folder / f"scan{k:03d}.3d", local @ threedtk.C * 100.0, fmt="%.2f")  # C^-1 = C^T: p C = C^T p
        M = threedtk.C.T @ T0[:3, :3] @ threedtk.C
        angles = np.degrees(Rotation.from_matrix(M).as_euler("XYZ"))
        t = threedtk.C.T @ T0[:3, 3] * 100.0
        (folder / f"scan{k:03d}.pose").write_text(
            " ".join(f"{v:.6f}" for v in t) + "\n" + " ".join(f"{v:.6f}" for v in angles) + "\n"
        )


def _path(count=6):
    return [se3.from_xyz_rpy(2.0 * k - 5, 0.3 * math.sin(k), 0.0, 0.0, 0.0, 0.15 * k) for k in range(count)]


def test_3dtk_files_come_back_in_our_frame(tmp_path):
    rng = np.random.default_rng(0)
    truth = _path(3)
    _write_scans(tmp_path, truth, truth, rng)
    scans = threedtk.scans(tmp_path)
    assert [s.index for s in scans] == [0, 1, 2]
    for scan, T in zip(scans, truth):
        np.testing.assert_allclose(scan.initial, T, atol=1e-6)
    world = se3.transform_points(scans[1].initial, scans[1].points())
    ground = world[np.abs(world[:, 2]) < 0.1, 2]
    assert abs(np.median(ground)) < 0.003 and len(ground) > 0.3 * len(world) and world[:, 2].max() > 7.9  # mast up


def test_stop_and_go_mode_recovers_the_true_poses_from_rough_initial_ones(tmp_path):
    rng = np.random.default_rng(1)
    truth = _path()
    initial = [
        T if k == 0 else T @ se3.from_xyz_rpy(*rng.normal(0, 0.25, 2), 0.0, 0.0, 0.0, rng.normal(0, math.radians(3)))
        for k, T in enumerate(truth)
    ]
    _write_scans(tmp_path, truth, initial, rng)
    result = map_scans(threedtk.scans(tmp_path))
    assert result.used == len(truth) - 1
    for T, E, T0 in zip(truth, result.poses, initial):
        assert np.linalg.norm(E[:3, 3] - T[:3, 3]) < 0.03
        assert np.degrees(np.linalg.norm(rotations.so3_log(T[:3, :3].T @ E[:3, :3]))) < 0.3
    (init_median, init_matched), (median, matched) = result.consistency["initial"], result.consistency["mapped"]
    # The measure without ground truth agrees (the ground matches under any planar error, so it moves less).
    assert matched > init_matched + 0.03 and median < 0.9 * init_median


@pytest.mark.parametrize(
    "files, message",
    [
        ({"scan000.3d": "1 2 3\n"}, r"scan000.3d: no scan000.pose beside it"),
        (
            {"scan000.3d": "1 2 3\n", "scan000.pose": "0 0 0\n0 0\n"},
            r"scan000.pose: expected x y z \(cm\) and rx ry rz",
        ),
        ({"scan000.3d": "1 2 x\n", "scan000.pose": "0 0 0\n0 0 0\n"}, r"scan000.3d: not x y z numbers"),
        ({"notes.txt": "hello\n"}, r"no scanNNN.3d or scanNNN.asc files"),
    ],
)
def test_malformed_3dtk_folders_are_named(tmp_path, files, message):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(RecordingError, match=message):
        scans = threedtk.scans(tmp_path)
        scans[0].points()


def test_a_3dtk_scan_in_metres_is_refused(tmp_path):
    rng = np.random.default_rng(3)
    np.savetxt(tmp_path / "scan000.3d", rng.uniform(-8, 8, (500, 3)), fmt="%.3f")  # metres, not cm
    (tmp_path / "scan000.pose").write_text("0 0 0\n0 0 0\n")
    with pytest.raises(RecordingError, match=r"scan000.3d: the median point is .* \(this looks like metres\)"):
        threedtk.scans(tmp_path)[0].points()


@needs_data
def test_hannover1_has_its_469_scans_and_942_m_path():
    scans = threedtk.scans(SHARED / "scans3d" / "hannover1")
    assert len(scans) == 469
    xyz = np.array([s.initial[:3, 3] for s in scans])
    assert np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum() == pytest.approx(942, abs=1.0)
    np.testing.assert_array_equal(scans[0].points(), scans[1].points())  # the README: scan000 and scan001 are identical
    assert len(threedtk.scans(SHARED / "scans3d" / "3dtk")[0].points()) == 81_360


def test_map_command_maps_a_folder_of_3dtk_scans(tmp_path):
    from typer.testing import CliRunner

    from platoon_slam.cli import app
    from platoon_slam.formats import tum

    truth = _path(3)
    _write_scans(tmp_path / "scans", truth, truth, np.random.default_rng(2))
    result = CliRunner().invoke(app, ["map", str(tmp_path / "scans"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    stamps, poses = tum.read(tmp_path / "out" / "scanner.tum")
    np.testing.assert_array_equal(stamps, [0, 1, 2])
    for T, E in zip(truth, poses):
        assert np.linalg.norm(E[:3, 3] - T[:3, 3]) < 0.03
    assert (tmp_path / "out" / "map.ply").stat().st_size > 1000
    import json

    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    # Three scans never revisit an earlier pass: no pairs, and the figure says so (null), not 0 m.
    assert summary["revisit_pairs"] == [] and summary["revisits"]["mapped"]["median_residual_m"] is None
    assert summary["consistency"]["mapped"]["matched_fraction"] > 0.5


def test_map_command_reads_the_stop_and_go_settings_from_config(tmp_path):
    """`--config` reaches the stop-and-go section: a map voxel of 0.5 m keeps far fewer points
    than the default 0.1 m."""
    import json

    from typer.testing import CliRunner

    from platoon_slam.cli import app

    truth = _path(3)
    _write_scans(tmp_path / "scans", truth, truth, np.random.default_rng(2))
    (tmp_path / "coarse.yaml").write_text("stop_and_go:\n  map_voxel: 0.5\n")
    points = {}
    for name, extra in (("default", []), ("coarse", ["--config", str(tmp_path / "coarse.yaml")])):
        result = CliRunner().invoke(app, ["map", str(tmp_path / "scans"), "--out", str(tmp_path / name), *extra])
        assert result.exit_code == 0, result.output
        points[name] = json.loads((tmp_path / name / "summary.json").read_text())
    assert points["coarse"]["map_points"] < points["default"]["map_points"] / 5


def test_loop_closure_brings_a_returning_path_back_onto_its_start(tmp_path):
    """A loop round the yard whose initial poses drift (a heading bias each step) and whose
    registrations are made to err the same way: closing on the first scans must pull the last
    ones back."""
    rng = np.random.default_rng(4)
    count = 30
    truth = [
        se3.from_xyz_rpy(6 * math.cos(a), 4 * math.sin(a), 0.0, 0.0, 0.0, a + math.pi / 2)
        for a in np.linspace(0, 2 * math.pi, count, endpoint=False) + 0.05
    ]  # no heading of exactly 90 deg: Euler angles stay unique
    drift, initial = se3.from_xyz_rpy(0, 0, 0, 0, 0, math.radians(0.8)), [truth[0]]
    for k in range(1, count):
        initial.append(initial[-1] @ se3.inverse(truth[k - 1]) @ truth[k] @ drift)
    _write_scans(tmp_path, truth, initial, rng)
    scans = threedtk.scans(tmp_path)
    # Registrations trusted no more than the initial steps: the drift stays unless a loop closes.
    # The steps' heading sigma (2 deg) puts the drift (23 deg at the end) within the 3 sigma the
    # closure search reaches.
    from platoon_slam.config import StopAndGoConfig

    weak = dict(information_scale=1e-6, prior_sigma_yaw_deg=2.0)
    open_loop = map_scans(scans, StopAndGoConfig(loop_closure=False, **weak))
    closed = map_scans(scans, StopAndGoConfig(**weak))
    end_open = np.linalg.norm(open_loop.poses[-1][:3, 3] - truth[-1][:3, 3])
    end_closed = np.linalg.norm(closed.poses[-1][:3, 3] - truth[-1][:3, 3])
    # The closures are as weak as the registrations here, and still pull the end more than half way back.
    assert closed.closures and end_open > 1.0 and end_closed < 0.5 * end_open, (end_open, end_closed, closed.closures)


def test_vertical_structure_is_what_stands_seen_level_whatever_the_scanner_tilt():
    """A wall stands out of the ground and a car's flat roof from any tilt of the scanner: only the
    wall's cells come back, on its line in the level frame with the scanner's heading."""
    from platoon_slam.config import PlaneClosureConfig
    from platoon_slam.graph.plane_closures import structure

    rng = np.random.default_rng(7)
    ground = np.column_stack([rng.uniform(-15, 15, 40_000), rng.uniform(-15, 15, 40_000), np.full(40_000, -0.5)])
    wall = np.column_stack([np.full(8000, 5.0), rng.uniform(-4, 4, 8000), rng.uniform(-0.5, 2.5, 8000)])
    roof = np.column_stack([rng.uniform(-4, -2, 4000), rng.uniform(1, 3, 4000), rng.uniform(0.9, 1.1, 4000)])
    level_world = np.vstack([ground, wall, roof])
    yaw = math.radians(30.0)
    T = se3.from_xyz_rpy(10.0, -3.0, 0.5, math.radians(8.0), math.radians(-5.0), yaw)
    level = se3.from_xyz_rpy(10.0, -3.0, 0.5, 0.0, 0.0, yaw)
    # The points as the tilted scanner sees them: the level world (in the level frame) moved into T's.
    points = se3.transform_points(se3.inverse(T) @ level, level_world)
    found = structure(points, T, PlaneClosureConfig())
    assert len(found) > 50
    assert np.all(np.abs(found[:, 0] - 5.0) < 0.15), "only the wall stands"
    assert found[:, 1].min() < -3.5 and found[:, 1].max() > 3.5


def test_the_earlier_loop_keys_are_read_and_ignored_with_a_warning(caplog):
    from platoon_slam.config import StopAndGoConfig

    with caplog.at_level("WARNING"):
        cfg = StopAndGoConfig.model_validate({"loop_radius_m": 3.0, "map_voxel": 0.2})
    assert cfg.map_voxel == 0.2
    assert "stop_and_go.loop_radius_m is no longer used" in caplog.text


def test_a_closure_in_the_plane_lifts_to_the_exact_3d_step_between_tilted_scans():
    """The plane relates two heading frames; with each scan's height and tilt, the lift is the
    3D step itself, and its move in the plane is zero (a tilt change alone is not one)."""
    from types import SimpleNamespace

    from platoon_slam.graph import plane_closures

    earlier = se3.from_xyz_rpy(3.0, -1.0, 0.4, math.radians(2.0), math.radians(-3.0), math.radians(40.0))
    later = se3.from_xyz_rpy(-2.0, 5.0, 1.1, math.radians(-1.5), math.radians(2.5), math.radians(-120.0))
    planar = se3.planar(se3.inverse(se3.heading_frame(earlier)) @ se3.heading_frame(later))
    lifted = plane_closures.seed(SimpleNamespace(T=planar), earlier, later)
    np.testing.assert_allclose(lifted, se3.inverse(earlier) @ later, atol=1e-12)
    retilted = lifted @ se3.from_xyz_rpy(0, 0, 0, math.radians(3.0), 0, 0)
    moved_m, moved_deg = plane_closures.planar_move(lifted, retilted)
    assert moved_m < 1e-12 and moved_deg < 1e-9
    moved_m, moved_deg = plane_closures.planar_move(lifted, lifted @ se3.from_xyz_rpy(0.3, 0.4, 0, 0, 0, 0.1))
    assert abs(moved_m - 0.5) < 1e-12 and abs(moved_deg - math.degrees(0.1)) < 1e-9
