"""Cooperative localisation (robots measuring each other's range and bearing) on a synthetic
MR.CLAM-format data set with known truth, and the real MR.CLAM data set's contents."""

import math
import os
from pathlib import Path

import numpy as np
import pytest

from platoon_slam.config import CooperativeConfig
from platoon_slam.modes import cooperative as co
from platoon_slam.datasets import mrclam
from platoon_slam.errors import RecordingError

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
needs_data = pytest.mark.skipif(not (SHARED / "mrclam").is_dir(), reason=f"MR.CLAM not found in {SHARED / 'mrclam'}")
BARCODES = [5, 14, 41, 32, 23]


def _write_data_set(folder: Path, seconds: float = 120.0, seed: int = 0) -> None:
    """Five robots on circles of different radii and speeds; odometry with a scale error and a
    turn-rate bias per robot (50 Hz); each robot sees the others every 0.5 s (noisy range and
    bearing); Vicon truth at 50 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 0.02)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "Barcodes.dat").write_text(
        "# Subject Barcode\n" + "".join(f"{k + 1}\t{b}\n" for k, b in enumerate(BARCODES)) + "6\t18\n"
    )
    (folder / "Landmark_Groundtruth.dat").write_text("# Barcode x y\n18 0.0 0.0 0.001 0.001\n")
    truth = []
    for k in range(5):
        radius, speed = 1.0 + 0.4 * k, 0.15 + 0.02 * k
        w = speed / radius
        theta = k * 1.2 + w * t
        x, y = radius * np.sin(theta) - radius * np.sin(k * 1.2), -radius * np.cos(theta) + radius * np.cos(k * 1.2)
        truth.append(np.column_stack([t, x + k, y, theta]))
        v_meas = speed * (1.0 + rng.normal(0, 0.03)) + rng.normal(0, 0.01, len(t))
        w_meas = w + rng.normal(0, 0.02) + rng.normal(0, 0.05, len(t))
        np.savetxt(
            folder / f"newRobot{k + 1}_Odometry.txt",
            np.column_stack([t, v_meas, w_meas]),
            fmt="%.6f",
            header="Time [s]    Forward Velocity [m/s]    Angular Velocity[rad/s]",
        )
        np.savetxt(folder / f"newRobot{k + 1}_Groundtruth.txt", truth[-1], fmt="%.6f", header="Time x y theta")
    for k in range(5):
        rows = []
        for i in range(0, len(t), 25):
            for j in range(6):  # the other robots, and the landmark at the origin (barcode 18)
                if j == k:
                    continue
                d = (truth[j][i, 1:3] if j < 5 else np.zeros(2)) - truth[k][i, 1:3]
                bearing = math.atan2(d[1], d[0]) - truth[k][i, 3]
                rows.append(
                    [
                        t[i],
                        BARCODES[j] if j < 5 else 18,
                        np.hypot(*d) + rng.normal(0, 0.03),
                        math.atan2(math.sin(bearing), math.cos(bearing)) + rng.normal(0, 0.02),
                    ]
                )
        np.savetxt(
            folder / f"newRobot{k + 1}_Measurement.txt", np.array(rows), fmt="%.6f", header="Time Subject range bearing"
        )


def test_robots_that_measure_each_other_are_localised_better_than_by_odometry(tmp_path):
    _write_data_set(tmp_path)
    data = mrclam.read(tmp_path)
    assert [len(r.measurements) for r in data.robots] == [5 * 240] * 5
    alone = co.errors(co.localise(data, cooperative=False), data)
    together = co.localise(data)  # landmarks off by default
    assert together.measurements == 5 * 4 * 240
    for (a_pos, a_head), (t_pos, t_head) in zip(alone, co.errors(together, data)):
        assert t_pos < 0.5 * a_pos and t_head < a_head, (alone, co.errors(together, data))
    anchored = co.localise(data, CooperativeConfig(landmarks=True))
    assert anchored.measurements == 5 * 5 * 240
    for (a_pos, _), (l_pos, l_head) in zip(alone, co.errors(anchored, data)):
        assert l_pos < 0.5 * a_pos and l_head < 2.0, co.errors(anchored, data)


def test_dead_reckoning_integrates_a_circle_exactly():
    t = np.arange(0.0, 10.0, 0.001)
    odometry = np.column_stack([t, np.full_like(t, 0.5), np.full_like(t, 0.25)])  # radius 2 m
    path = co.dead_reckoning(odometry, np.array([0.0, 0.0, 0.0]), np.array([0.0, 2 * math.pi]))
    expected = [2 * math.sin(math.pi / 2), 2 - 2 * math.cos(math.pi / 2), math.pi / 2]
    np.testing.assert_allclose(path[1], expected, atol=1e-3)


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("newRobot1_Odometry.txt", "0 0 0\n0.02 x 0\n", r"newRobot1_Odometry.txt: a field is not a number"),
        (
            "newRobot1_Odometry.txt",
            "0.04 0 0\n0.02 0 0\n",
            r"newRobot1_Odometry.txt: time goes backwards at data row 2",
        ),
        ("newRobot2_Measurement.txt", "1.0 5 2.0\n", r"newRobot2_Measurement.txt: data row 1 has 3 fields, 4 expected"),
    ],
)
def test_malformed_files_are_named(tmp_path, name, text, message):
    _write_data_set(tmp_path, seconds=2.0)
    (tmp_path / name).write_text(text)
    with pytest.raises(RecordingError, match=message):
        mrclam.read(tmp_path)


@needs_data
def test_the_real_data_set_has_the_robot_to_robot_measurements_its_readme_counts():
    data = mrclam.read(SHARED / "mrclam")
    assert sum(int((r.measurements[:, 1] <= 5).sum()) for r in data.robots) == 9138
    assert all(abs(r.odometry[-1, 0] - 1899.96) < 0.05 for r in data.robots)
    # Landmarks are keyed by barcode in the file: barcode 7 is subject 8 (and subject 7 is barcode 45).
    assert sorted(data.landmarks) == list(range(6, 21))
    np.testing.assert_allclose(data.landmarks[8], [1.58359641, -4.93831520])
    np.testing.assert_allclose(data.landmarks[7], [0.17983153, -5.45476423])


def test_map_command_localises_an_mrclam_folder_and_reads_its_settings_from_config(tmp_path):
    """`platoon-slam map` recognises the data set by content, writes each robot's trajectory
    (TUM) and reports their errors against the data set's own Vicon poses; `--config` reaches
    the cooperative section (the landmarks add their measurements)."""
    import json

    from typer.testing import CliRunner

    from platoon_slam.cli import app
    from platoon_slam.formats import tum

    _write_data_set(tmp_path / "data", seconds=60.0)
    (tmp_path / "landmarks.yaml").write_text("cooperative:\n  landmarks: true\n")
    runs = {}
    for name, extra in (("robots", []), ("landmarks", ["--config", str(tmp_path / "landmarks.yaml")])):
        result = CliRunner().invoke(app, ["map", str(tmp_path / "data"), "--out", str(tmp_path / name), *extra])
        assert result.exit_code == 0, result.output
        runs[name] = json.loads((tmp_path / name / "summary.json").read_text())
    assert runs["robots"]["measurements_used"] == 5 * 4 * 120
    assert runs["landmarks"]["measurements_used"] == 5 * 5 * 120
    data = mrclam.read(tmp_path / "data")
    for k, robot in enumerate(data.robots, start=1):
        stamps, poses = tum.read(tmp_path / "robots" / f"robot{k}.tum")
        truth = np.column_stack([np.interp(stamps, robot.truth[:, 0], robot.truth[:, c]) for c in (1, 2)])
        rms = float(np.sqrt(np.mean(np.sum((poses[:, :2, 3] - truth) ** 2, axis=1))))
        assert rms < 0.3, (k, rms)
        reported = runs["robots"]["rms_error_against_vicon"][k - 1]["position_m"]
        assert abs(reported - rms) < 0.01, (k, reported, rms)  # the same figure, computed from the files
    manifest = json.loads((tmp_path / "robots" / "manifest.json").read_text())
    assert manifest["mode"] == "cooperative 2D"
