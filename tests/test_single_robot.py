"""CARMEN logs read and mapped in the single-robot 2D mode: a synthetic log of a known room
(analytic ray casting, drifting odometry) against its true path, malformed logs, and the real
benchmark logs' contents against the data's README."""

import gzip
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from platoon_slam.cli import app
from platoon_slam.datasets import carmen, urg04lx
from platoon_slam.errors import RecordingError
from platoon_slam.evaluation import metrics
from platoon_slam.geometry import se2, se3
from platoon_slam.formats import tum
from platoon_slam.modes.single_robot import map_scans, read_log

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
needs_data = pytest.mark.skipif(
    not (SHARED / "carmen").is_dir(), reason=f"CARMEN logs not found in {SHARED / 'carmen'}"
)

# A 12 x 8 m room with two pillars and an alcove: walls as segments (x0, y0, x1, y1).
WALLS = np.array(
    [
        [0, 0, 12, 0],
        [12, 0, 12, 8],
        [12, 8, 7, 8],
        [7, 8, 7, 9.5],
        [7, 9.5, 5, 9.5],
        [5, 9.5, 5, 8],
        [5, 8, 0, 8],
        [0, 8, 0, 0],
        [3, 3, 4, 3],
        [4, 3, 4, 4],
        [4, 4, 3, 4],
        [3, 4, 3, 3],
        [8, 5, 9.5, 5],
        [9.5, 5, 9.5, 5.6],
        [9.5, 5.6, 8, 5.6],
        [8, 5.6, 8, 5],
    ],
    float,
)


def _ranges(pose: np.ndarray, angles: np.ndarray, walls: np.ndarray = WALLS) -> np.ndarray:
    """Exact distance along each beam to the nearest of ``walls`` (segments x0 y0 x1 y1)."""
    x, y, th = pose
    d = np.stack([np.cos(th + angles), np.sin(th + angles)], 1)[:, None, :]  # (B, 1, 2)
    a, b = walls[None, :, :2], walls[None, :, 2:]
    e = b - a
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    w = a - np.array([x, y])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denom
        u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    return np.where(hit, t, np.inf).min(axis=1)


def _true_path() -> np.ndarray:
    """Two laps round the room, a scan every 0.4 m."""
    corners = np.array([[1.5, 1.5], [10.5, 1.5], [10.5, 6.5], [6, 6.8], [1.5, 6.5], [1.5, 1.5]])
    pts = []
    for lap in range(2):
        for p, q in zip(corners[:-1], corners[1:]):
            n = int(np.linalg.norm(q - p) / 0.4)
            pts += [p + (q - p) * k / n for k in range(n)]
    pts = np.array(pts)
    heading = np.arctan2(*np.roll(pts, -1, 0).T[::-1] - pts.T[::-1])
    return np.column_stack([pts, np.unwrap(heading)])


def _write_log(
    path: Path,
    rng,
    drift_deg_per_m: float = 1.5,
    scale: float = 1.0,
    beams: int = 181,
    odom_lines: bool = True,
    corrected: bool = False,
) -> np.ndarray:
    """A log of two laps round the room; its odometry in ODOM lines, or (``odom_lines`` False) only
    in the FLASER lines' odometry fields, as a raw CARMEN log without ODOM lines carries it.
    ``corrected``: as the benchmark logs write the ODOM lines, re-anchored after each laser line
    to its (true) pose, the wheel motion since added to that."""
    truth = _true_path()
    angles = -math.pi / 2 + np.arange(beams) * (math.pi / (beams - 1))
    odom, lines = truth[0].copy(), ["# synthetic CARMEN log", "PARAM robot_front_laser_max 81.9 pippo 0"]
    for k, pose in enumerate(truth):
        last = odom
        if k:
            step = se2.to_xytheta(se2.inverse(se2.from_xytheta(*truth[k - 1])) @ se2.from_xytheta(*pose))
            dist = math.hypot(step[0], step[1])
            noisy = step * [1.03, 1.0, 1.0] + [0, 0, math.radians(drift_deg_per_m) * dist]  # slip and a turning bias
            odom = se2.to_xytheta(se2.from_xytheta(*odom) @ se2.from_xytheta(*noisy))
        written = odom
        if corrected and k:
            moved = se2.inverse(se2.from_xytheta(*last)) @ se2.from_xytheta(*odom)
            written = se2.to_xytheta(se2.from_xytheta(*truth[k - 1]) @ moved)
        if odom_lines:
            lines.append("ODOM " + " ".join(f"{v:.6f}" for v in written) + f" 0 0 0 {k:.3f} pippo {k:.3f}")
        r = np.minimum(_ranges(pose, angles) + rng.normal(0, 0.01, beams), 81.91) * scale
        lines.append(
            f"FLASER {beams} "
            + " ".join(f"{v:.3f}" for v in r)
            + " "
            + " ".join(f"{v:.6f}" for v in [*pose, *(pose if odom_lines else odom)])
            + f" {k + 0.5:.3f} pippo {k + 0.5:.3f}"
        )
        if corrected:
            lines.append("ODOM " + " ".join(f"{v:.6f}" for v in pose) + " 0 0 0 0 pippo 0")
        lines.append("NEFF 1.0")
    with gzip.open(path, "wt") as f:
        f.write("\n".join(lines) + "\n")
    return truth


def test_a_synthetic_carmen_log_is_read_as_written(tmp_path):
    truth = _write_log(tmp_path / "room.log.gz", np.random.default_rng(0))
    assert carmen.is_carmen(tmp_path / "room.log.gz")
    log = carmen.read(tmp_path / "room.log.gz")
    assert (
        len(log.scans) == len(truth)
        and log.odometry_lines == len(truth)
        and log.skipped == {"PARAM": 1, "NEFF": len(truth)}
    )
    np.testing.assert_allclose(np.array([s.pose for s in log.scans]), truth, atol=1e-6)
    scan = log.scans[0]
    assert scan.angles[0] == pytest.approx(-math.pi / 2) and scan.angles[-1] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(scan.ranges, _ranges(truth[0], scan.angles), atol=0.05)
    assert scan.odometry is not None and scan.stamp == pytest.approx(0.5)


def test_single_robot_mode_maps_the_room_far_better_than_its_odometry(tmp_path):
    truth = _write_log(tmp_path / "room.log.gz", np.random.default_rng(1))
    scan_log = read_log(tmp_path / "room.log.gz")
    result = map_scans(scan_log.scans, scan_log.odometry, scan_log.stamps, calibrate=True)
    gt = se3.from_se2(np.array([se2.from_xytheta(*p) for p in truth]))
    odometry = se3.from_se2(np.array([se2.from_xytheta(*p) for p in scan_log.odometry]))
    ours, theirs = metrics.ate_rmse(se3.from_se2(result.poses), gt), metrics.ate_rmse(odometry, gt)
    assert theirs > 0.5 and ours < 0.05, (ours, theirs)
    assert any(c.accepted for c in result.closures)  # the second lap closes on the first
    step_scale, drift = result.wheels  # the log's 3 % slip and 1.5°/m turning bias, found against ICP
    assert step_scale == pytest.approx(1.03, abs=0.01) and math.degrees(drift) == pytest.approx(1.5, abs=0.15)
    assert result.odometry_scale[0] == pytest.approx(1.0, abs=0.01)  # nothing left for the final scaling


def test_a_log_without_odom_lines_is_mapped_with_the_laser_lines_odometry(tmp_path):
    truth = _write_log(tmp_path / "room.log", np.random.default_rng(3), odom_lines=False)
    _write_log(tmp_path / "with.log", np.random.default_rng(3))
    log, reference = carmen.read(tmp_path / "room.log"), carmen.read(tmp_path / "with.log")
    assert log.odometry_lines == 0 and log.odometry_source == "laser lines"
    assert reference.odometry_source == "ODOM lines"
    # the same drifting odometry either way, and not the (true) pose fields beside it
    odometry = np.array([s.odometry for s in log.scans])
    np.testing.assert_allclose(odometry, np.array([s.odometry for s in reference.scans]), atol=1e-6)
    assert np.abs(odometry[-1, :2] - truth[-1, :2]).max() > 0.5
    result = CliRunner().invoke(app, ["map", str(tmp_path / "room.log"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["with_odometry"] == len(truth) and summary["odometry_source"] == "laser lines"


def test_a_corrected_log_s_re_anchored_odom_lines_give_the_wheel_odometry_alone(tmp_path):
    truth = _write_log(tmp_path / "raw.log", np.random.default_rng(5))
    _write_log(tmp_path / "corrected.log", np.random.default_rng(5), corrected=True)
    raw, corrected = carmen.read(tmp_path / "raw.log"), carmen.read(tmp_path / "corrected.log")
    odometry = np.array([s.odometry for s in corrected.scans])
    # the same drifting odometry as the raw log's (printed to 6 decimals, chained), not the reference
    np.testing.assert_allclose(odometry, np.array([s.odometry for s in raw.scans]), atol=1e-4)
    # read as written, it would be the scan before's true pose plus one step: near the truth
    assert np.abs(odometry[-1, :2] - truth[-1, :2]).max() > 0.5


def test_a_raw_log_s_odometry_is_read_as_written_where_it_stands_still(tmp_path):
    """A raw log whose laser lines carry the odometry as their pose: an ODOM line equal to the
    laser line before it is a robot standing still, not a re-anchoring."""
    ranges = " ".join(["2.0"] * 181)
    odometry = [(0, 0, 0), (0, 0, 0), (0, 0, 0), (0.5, 0, 0.1), (0.5, 0, 0.1), (1.0, 0.1, 0.2)]
    lines = []
    for k, pose in enumerate(odometry):
        xyt = " ".join(map(str, pose))
        lines += [f"ODOM {xyt} 0 0 0 {k} pippo {k}", f"FLASER 181 {ranges} {xyt} {xyt} {k + 0.5} pippo {k + 0.5}"]
    (tmp_path / "raw.log").write_text("\n".join(lines) + "\n")
    log = carmen.read(tmp_path / "raw.log")
    np.testing.assert_array_equal(np.array([s.odometry for s in log.scans]), np.array(odometry))


def test_map_command_recognises_a_carmen_log_by_content(tmp_path):
    truth = _write_log(tmp_path / "room.clf", np.random.default_rng(2))  # gzip, whatever the name says
    result = CliRunner().invoke(app, ["map", str(tmp_path / "room.clf"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    stamps, poses = tum.read(tmp_path / "out" / "robot.tum")
    np.testing.assert_allclose(stamps, np.arange(len(truth)) + 0.5)  # the log's own stamps
    ref_stamps, ref = tum.read(tmp_path / "out" / "reference.tum")
    np.testing.assert_allclose(ref[:, :2, 3], truth[:, :2], atol=1e-6)
    assert metrics.ate_rmse(poses, ref) < 0.05
    # the second lap passes where the first did: at the log's (true) poses its walls land on the
    # first lap's (within 0.1 m of a sample, which the beams' 1° spacing far off leaves out), at
    # ours as well as at the truth; the table says so
    revisits = json.loads((tmp_path / "out" / "summary.json").read_text())["revisits"]
    assert revisits["pairs"] > 20 and revisits["log_poses"] > 0.85
    assert abs(revisits["ours"] - revisits["log_poses"]) < 0.03
    assert "consistency where the path returns" in result.output and f"{revisits['pairs']} pairs" in result.output


def test_a_log_without_poses_of_its_own_scores_its_revisits_at_ours_alone(tmp_path):
    """A URG-04LX log carries no poses: the revisits are scored at ours, the log's left null."""
    from dataclasses import replace

    from platoon_slam.outputs.single_robot import revisits

    _write_log(tmp_path / "room.log.gz", np.random.default_rng(2))
    scan_log = replace(read_log(tmp_path / "room.log.gz"), reference=None)
    result = map_scans(scan_log.scans, scan_log.odometry, scan_log.stamps)
    figures = revisits(result, scan_log)
    assert figures["pairs"] > 20 and figures["ours"] > 0.85 and figures["log_poses"] is None


@pytest.mark.parametrize(
    "text, message",
    [
        ("FLASER 3 1 2\n", r":1: FLASER is cut short"),
        ("FLASER 3 1 2 x 0 0 0 0 0 0 1 pippo 1\n", r":1: a field of FLASER is not a number"),
        ("FLASER -4 1 2\n", r":1: FLASER reading count -4 is not plausible"),
        ("ODOM 1 2\n", r":1: ODOM is cut short"),
        ("PARAM a b\n", r": no laser lines"),
        ("FLASER 3 1200 2500 3000 0 0 0 0 0 0 1 pippo 1\n", r": the median range is 2500; .* millimetres"),
    ],
)
def test_malformed_carmen_logs_name_the_line(tmp_path, text, message):
    bad = tmp_path / "bad.log"
    bad.write_text(text)
    with pytest.raises(RecordingError, match="bad.log" + message):
        carmen.read(bad)


def test_truncated_gzip_log_is_an_error_not_a_short_map(tmp_path):
    _write_log(tmp_path / "room.log.gz", np.random.default_rng(3))
    data = (tmp_path / "room.log.gz").read_bytes()
    (tmp_path / "cut.log.gz").write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="cut.log.gz: not a CARMEN text log, or a truncated or damaged gzip"):
        carmen.read(tmp_path / "cut.log.gz")


@needs_data
def test_the_real_logs_have_the_scans_and_beams_the_data_readme_lists():
    listed = {
        "aces": (440, 180),
        "csail": (406, 361),
        "freiburg-079": (4791, 360),
        "freiburg-101": (292, 360),
        "freiburg-campus": (2008, 360),
        "infinite-corridor": (1941, 180),
        "seattle": (241, 361),
        "orebro": (237, 181),
        "belgioioso": (395, 361),
        "fhw": (488, 180),
        "edmonton": (340, 180),
        "acapulco": (861, 181),
    }
    # scans with nothing but a re-anchoring ODOM line since the one before: no wheel odometry
    without_odometry = {"orebro": 219, "seattle": 1}
    for name, (scans, beams) in listed.items():
        log = carmen.read(SHARED / "carmen" / f"{name}-corrected.log.gz")
        assert (len(log.scans), len(log.scans[0].ranges)) == (scans, beams), name
        assert all(s.pose is not None for s in log.scans)
        assert sum(s.odometry is None for s in log.scans) == without_odometry.get(name, 0), name


@needs_data
def test_urg04lx_logs_are_recognised_and_not_taken_for_carmen():
    path = SHARED / "urg04lx" / "exp1.dat"
    assert urg04lx.is_urg04lx(path) and not carmen.is_carmen(path)
    scan_log = read_log(path)
    assert scan_log.kind == "URG-04LX" and len(scan_log.scans) == 756
    assert scan_log.nominal_odometry and all(o is not None for o in scan_log.odometry)  # from the encoder ticks


def test_wheel_odometry_integrates_straight_lines_spins_and_circles():
    r, h, ticks = 0.077, 0.165, 2000
    straight = urg04lx.wheel_odometry(np.array([[0, 0], [2000, 2000], [4000, 4000]]), r, h, ticks)
    np.testing.assert_allclose(straight, [[0, 0, 0], [2 * np.pi * r, 0, 0], [4 * np.pi * r, 0, 0]], atol=1e-12)
    spin = urg04lx.wheel_odometry(np.array([[0, 0], [-1000, 1000]]), r, h, ticks)
    np.testing.assert_allclose(spin[1], [0, 0, np.pi * r / h], atol=1e-12)  # each wheel pi r along a circle of radius h
    steps = np.arange(360)[:, None] * np.array([[9.0, 11.0]])  # left and right at a constant ratio: a circle
    circle = urg04lx.wheel_odometry(steps, r, h, ticks)
    per_tick = 2 * np.pi * r / ticks
    radius = h * (9 + 11) / (11 - 9)  # centre (0, radius), left of the start
    np.testing.assert_allclose(np.hypot(circle[:, 0], circle[:, 1] - radius), radius, rtol=1e-4)
    np.testing.assert_allclose(circle[-1, 2], 359 * per_tick * 2 / (2 * h), rtol=1e-12)


def test_odometry_scale_recovers_a_wrong_wheel_radius_and_axle():
    from platoon_slam.modes.single_robot import odometry_scale

    rng = np.random.default_rng(0)
    icp = [se2.from_xytheta(rng.uniform(0.05, 0.3), rng.normal(0, 0.01), rng.normal(0, 0.05)) for _ in range(200)]
    odometry = [se2.from_xytheta(1.25 * x, 1.25 * y, 1.4 * th) for x, y, th in map(se2.to_xytheta, icp)]
    odometry[3], icp[7] = None, None  # a step without odometry, a step ICP refused
    forward, turning = odometry_scale(odometry, icp)
    assert forward == pytest.approx(1 / 1.25, rel=1e-9) and turning == pytest.approx(1 / 1.4, rel=1e-9)
    assert odometry_scale(odometry[:10], icp[:10]) == (1.0, 1.0)  # too few steps to tell


def test_progress_counts_the_work_of_every_phase_in_order(tmp_path):
    _write_log(tmp_path / "room.log.gz", np.random.default_rng(4))
    scan_log = read_log(tmp_path / "room.log.gz")
    heard = []
    map_scans(
        scan_log.scans,
        scan_log.odometry,
        scan_log.stamps,
        calibrate=True,
        progress=lambda phase, done, total, detail="": heard.append((phase, done, total)),
    )
    phases = list(dict.fromkeys(p for p, _, _ in heard))
    n = len(scan_log.scans)
    assert phases[0] == "registering scans" and phases[-1] == "building the map"
    passes = [p for p in phases if p.startswith("closing loops")]
    assert passes and phases.index(passes[0]) < phases.index("optimising with the loop closures")
    for phase in phases:  # each phase appears once, its count only grows, and a counted one ends full
        calls = [(d, t) for p, d, t in heard if p == phase]
        assert heard.index((phase, *calls[0])) == min(k for k, h in enumerate(heard) if h[0] == phase)
        assert all(b[0] >= a[0] for a, b in zip(calls, calls[1:]))
        if calls[0][1] is not None:
            assert calls[-1][0] == calls[-1][1]
    assert [(d, t) for p, d, t in heard if p == "registering scans"][-1] == (n, n)
    # Closing as it goes counts every scan: the work that once ran behind a full bar.
    assert all(max(d for p, d, _ in heard if p == phase) == n for phase in passes)
    contiguous = [p for k, (p, _, _) in enumerate(heard) if k == 0 or heard[k - 1][0] != p]
    assert contiguous == phases  # no phase comes back after another began


def _steps(rng, n: int) -> list:
    """Forward steps of 0.2-1 m with turns of a few degrees, as a robot drives."""
    return [se2.from_xytheta(rng.uniform(0.2, 1.0), rng.normal(0, 0.02), rng.normal(0, 0.1)) for _ in range(n)]


def test_wheel_drift_learns_the_wheels_systematic_error_and_takes_it_out():
    from platoon_slam.modes.wheel_drift import WheelDrift

    rng = np.random.default_rng(3)
    truth = _steps(rng, 150)
    drift = math.radians(2.0)  # the wheels' heading drifts 2°/m, their steps 5 % long
    wheels = [se2.from_xytheta(1.05 * x, 1.05 * y, th + drift * x) for x, y, th in map(se2.to_xytheta, truth)]
    icp = [T @ se2.from_xytheta(rng.normal(0, 0.005), rng.normal(0, 0.005), rng.normal(0, 0.002)) for T in truth]
    icp[10] = se2.from_xytheta(0.0, 0.0, 0.5)  # one registration in a wrong minimum
    fit = WheelDrift(200)
    for o, i in zip(wheels[:100], icp[:100]):
        fit.add(o, i)
    assert fit.scale == pytest.approx(1.05, abs=0.01)
    assert math.degrees(fit.drift_per_m) == pytest.approx(2.0, abs=0.1)
    errors = [se2.to_xytheta(se2.inverse(t) @ fit.corrected(o)) for t, o in zip(truth[100:], wheels[100:])]
    raw = [se2.to_xytheta(se2.inverse(t) @ o) for t, o in zip(truth[100:], wheels[100:])]
    # the steps ICP did not see, corrected to ICP's own noise (the raw ones are off by 1.2° RMS)
    rms_raw = np.degrees(np.sqrt(np.mean(np.array(raw)[:, 2] ** 2)))
    assert np.degrees(np.abs(np.array(errors)[:, 2])).max() < 0.2 and rms_raw > 1.0


def test_wheel_drift_leaves_calibrated_wheels_as_they_are():
    from platoon_slam.modes.wheel_drift import WheelDrift

    rng = np.random.default_rng(4)
    truth = _steps(rng, 200)
    # noisy wheels (1 cm and 3° a step), calibrated
    wheels = [T @ se2.from_xytheta(rng.normal(0, 0.01), rng.normal(0, 0.01), rng.normal(0, 0.05)) for T in truth]
    fit = WheelDrift(200)
    for o, t in zip(wheels, truth):
        fit.add(o, t)
    assert (fit.scale, fit.drift_per_m) == (1.0, 0.0)  # nothing stands clear of the noise
    np.testing.assert_array_equal(fit.corrected(wheels[0]), se2.from_xytheta(*se2.to_xytheta(wheels[0])))
