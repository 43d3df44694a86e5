"""The recording: round trips, independent reading, determinism, the ground-truth fence."""

import hashlib
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader

from platoon_slam import topics
from platoon_slam.datasets import Recording
from platoon_slam.datasets.rosbag import summarize
from platoon_slam.errors import RecordingError
from platoon_slam.formats.bag_writer import BagRecorder, T, header
from platoon_slam.simulation.run import simulate


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_written_messages_read_back_equal(tmp_path):
    ranges = np.array([0.5, np.inf, -np.inf, 3.25], dtype=np.float32)
    scan = T["sensor_msgs/msg/LaserScan"](
        header=header(1.5, "lead/laser"),
        angle_min=-2.0,
        angle_max=2.0,
        angle_increment=0.01,
        time_increment=1e-4,
        scan_time=0.1,
        range_min=0.02,
        range_max=4.0,
        ranges=ranges,
        intensities=np.zeros(0, np.float32),
    )
    tilt = T["sensor_msgs/msg/JointState"](
        header=header(1.5, "lead/tilt_base"),
        name=["lead/tilt_joint"],
        position=np.array([0.2618]),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    note = T["std_msgs/msg/String"](data=json.dumps({"cycle": 3}))
    with BagRecorder(tmp_path / "rt.mcap") as rec:
        rec.write("/lead/tilt", "sensor_msgs/msg/JointState", tilt, 1.5)
        rec.write("/lead/scan", "sensor_msgs/msg/LaserScan", scan, 1.5)
        rec.write("/platoon/phase", "std_msgs/msg/String", note, 2.0)
    with Recording(tmp_path / "rt.mcap") as rd:
        got = list(rd.messages())
        scans = list(rd.laser_scans("lead"))
    assert [g[0] for g in got] == ["/lead/tilt", "/lead/scan", "/platoon/phase"]
    back = got[1][2]
    np.testing.assert_array_equal(back.ranges, ranges)
    assert back.header.frame_id == "lead/laser" and back.angle_increment == pytest.approx(0.01)
    assert got[2][2].data == note.data
    assert scans[0].tilt == pytest.approx(0.2618) and scans[0].stamp == pytest.approx(1767225601.5)
    np.testing.assert_array_equal(scans[0].ranges, ranges.astype(float))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from platoon_slam.config import validate

    cfg = validate({"seed": 4, "world": {"type": "lava-tube", "length": 8.0}, "platoon": {"cycles": 3}})
    path = tmp_path_factory.mktemp("bags") / "tube.mcap"
    return cfg, simulate(cfg, path)


def test_simulated_bag_opens_independently_with_rosbags(run):
    cfg, result = run
    # The single .mcap file, read by rosbags' own readers (no metadata.yaml next to it).
    with Rosbag2Reader(result.path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    assert counts == result.messages
    assert types[topics.scan("lead")] == "sensor_msgs/msg/LaserScan"
    assert types[topics.imu("follower")] == "sensor_msgs/msg/Imu"
    assert types[topics.odom("lead")] == "nav_msgs/msg/Odometry"
    assert types[topics.tilt("lead")] == "sensor_msgs/msg/JointState"
    assert types[topics.TF_STATIC] == "tf2_msgs/msg/TFMessage"
    assert types[topics.gt_pose("lead")] == "geometry_msgs/msg/PoseStamped"
    with AnyReader([result.path]) as reader:
        conn = next(c for c in reader.connections if c.topic == topics.scan("lead"))
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
    assert len(msg.ranges) == 683 and msg.range_max == pytest.approx(4.0)
    # Every sweep scan is tagged with a tilt from the configured sweep (quantised by the servo).
    sweep = np.radians(np.arange(cfg.servo.sweep_min_deg, cfg.servo.sweep_max_deg + 1e-9, cfg.servo.step_deg))
    assert counts[topics.scan("lead")] == len(sweep) * result.cycles


def test_tilts_follow_the_sweep(run):
    cfg, result = run
    with Recording(result.path) as rec:
        tilts = np.array([s.tilt for s in rec.laser_scans("lead")])
    sweep = np.radians(np.arange(cfg.servo.sweep_min_deg, cfg.servo.sweep_max_deg + 1e-9, cfg.servo.step_deg))
    expected = np.tile(sweep, result.cycles)
    err = tilts - expected
    # Backlash (0.1 deg sigma) plus quantisation to 300/1024 deg steps.
    assert np.abs(err).max() < np.radians(0.6)
    step = np.radians(cfg.servo.resolution_deg)
    np.testing.assert_allclose(tilts / step, np.round(tilts / step), atol=1e-6)


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path):
    from platoon_slam.config import validate

    def bag(seed, folder):
        cfg = validate({"seed": seed, "world": {"type": "sandpit", "path_length": 5.0}, "platoon": {"cycles": 2}})
        return simulate(cfg, tmp_path / folder / "run.mcap").path

    # The file name is stored inside the MCAP (rosbag2 metadata), so compare equal names.
    a, b, c = bag(1, "a"), bag(1, "b"), bag(2, "c")
    assert _sha(a) == _sha(b)
    assert _sha(a) != _sha(c)


def test_ground_truth_is_fenced_off(run):
    _, result = run
    with Recording(result.path) as rec:
        assert not any(topics.is_ground_truth(t) for t in rec.topics())
        assert all(not topics.is_ground_truth(topic) for topic, _, _ in rec.messages())
        with pytest.raises(RecordingError, match="ground truth"):
            list(rec.messages([topics.gt_pose("lead")]))
        gt = {topic for topic, _, _ in rec.ground_truth_messages()}
    assert {topics.GT_WORLD, topics.gt_pose("lead"), topics.gt_pose("follower"), topics.GT_PLATOON} <= gt


def test_rosbag2_folder_output(tmp_path):
    from platoon_slam.config import validate

    cfg = validate({"world": {"type": "sandpit", "path_length": 5.0}, "platoon": {"cycles": 1}})
    simulate(cfg, tmp_path / "run_bag")
    assert (tmp_path / "run_bag" / "metadata.yaml").is_file()
    with Recording(tmp_path / "run_bag") as rec:
        assert topics.scan("follower") in rec.topics()


def test_failed_run_leaves_no_recording(tmp_path):
    from platoon_slam.config import validate

    cfg = validate({"world": {"type": "sandpit", "path_length": 5.0}, "platoon": {"cycles": 3}})

    def fail(cycle):
        if cycle == 1:
            raise RuntimeError("robot fell over")

    with pytest.raises(RuntimeError):
        simulate(cfg, tmp_path / "broken.mcap", on_cycle=fail)
    assert list(tmp_path.iterdir()) == []


def test_info_summary(run):
    _, result = run
    s = summarize(result.path)
    assert s["cycles"] == result.cycles
    assert s["robots"] == ["lead", "follower"]
    assert s["duration_s"] == pytest.approx(result.duration_s, abs=0.2)
    names = {t["name"] for t in s["topics"]}
    assert topics.scan("lead") in names and not any(topics.is_ground_truth(n) for n in names)
    gt = s["ground_truth"]
    assert gt["world"]["name"] == "lava-tube"
    # Wheel odometry on sand overstates the true path.
    assert s["odometry_path_m"]["lead"] > gt["path_m"]["lead"] > 0


def test_unreadable_recording_names_the_file(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap")
    with pytest.raises(RecordingError, match="junk.mcap"):
        with Recording(junk):
            pass
    with pytest.raises(RecordingError, match="not found"):
        Recording(tmp_path / "absent.mcap")


def test_imu_orientation_read_from_cdr_bytes_equals_the_full_decode(tmp_path):
    from platoon_slam.geometry import rotations

    # Frame names of every length modulo 8, so that every alignment pad is exercised.
    frames = ["", "a", "ab", "imu", "lead", "lead/", "lead/im", "lead/imu"]
    rng = np.random.default_rng(5)
    quats = rng.normal(size=(len(frames), 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    Imu, Quaternion, Vector3 = (
        T["sensor_msgs/msg/Imu"],
        T["geometry_msgs/msg/Quaternion"],
        T["geometry_msgs/msg/Vector3"],
    )
    with BagRecorder(tmp_path / "imu.mcap") as rec:
        for i, (frame, q) in enumerate(zip(frames, quats)):
            msg = Imu(
                header=header(1.0 + i, frame),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                orientation_covariance=np.zeros(9),
                angular_velocity=Vector3(x=0.1 * i, y=-0.2, z=0.3 + i),
                # the last message has no rates (the ROS convention: covariance -1)
                angular_velocity_covariance=np.eye(3).ravel() * (-1.0 if i == len(quats) - 1 else 0.01),
                linear_acceleration=Vector3(x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            rec.write("/lead/imu", "sensor_msgs/msg/Imu", msg, 1.0 + i)
    from platoon_slam.datasets.rosbag import _cdr_imu_orientation

    with Recording(tmp_path / "imu.mcap") as rd:
        lazies = [lazy for _, _, lazy in rd.messages(["/lead/imu"], lazy=True)]
        full = [lazy.get().orientation for lazy in lazies]
        np.testing.assert_array_equal([_cdr_imu_orientation(lazy.raw) for lazy in lazies], quats)  # the fast path
        np.testing.assert_array_equal([[o.x, o.y, o.z, o.w] for o in full], quats)
        np.testing.assert_array_equal([lazy.imu_orientation() for lazy in lazies], quats)
        assert _cdr_imu_orientation(lazies[0].raw[:40]) is None  # cut short: not this layout
        rates = [lazy.imu_angular_velocity() for lazy in lazies]
        assert rates[-1] is None
        np.testing.assert_array_equal(rates[:-1], [[0.1 * i, -0.2, 0.3 + i] for i in range(len(quats) - 1)])
    # ... and the many-at-once roll, pitch, yaw equal the matrix route.
    expected = [rotations.to_rpy(rotations.from_quaternion(q)) for q in quats]
    np.testing.assert_allclose(rotations.rpy_of_quaternions(quats), expected, atol=1e-12)


def test_prefetched_keeps_order_passes_errors_and_stops_with_its_consumer():
    import threading

    from platoon_slam.datasets.cycles import prefetched

    assert list(prefetched(iter(range(50)), depth=3)) == list(range(50))

    def failing():
        yield 1
        yield 2
        raise RecordingError("bad chunk")

    got = []
    with pytest.raises(RecordingError, match="bad chunk"):
        for item in prefetched(failing()):
            got.append(item)
    assert got == [1, 2]  # what came before the error is delivered first
    endless = prefetched(iter(range(10**9)), depth=2)
    assert next(endless) == 0
    endless.close()  # the consumer leaves: the reader thread must end, not hang
    assert not any(t.name == "read-cycles" for t in threading.enumerate())


def _reader_children():
    """Our live read_ahead child processes, found in /proc (Linux)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == os.getpid() and b"_serve_cycles" in cmdline:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the child process in /proc")
def test_read_ahead_in_a_child_process_yields_what_read_cycles_does(run, tmp_path):
    from platoon_slam.datasets.cycles import read_ahead, read_cycles

    _, result = run
    with Recording(result.path) as rec:
        expected = list(read_cycles(rec))
    got = list(read_ahead(result.path))
    assert [c.index for c in got] == [c.index for c in expected] and len(got) >= 3
    for a, b in zip(got, expected):
        assert a.stamp == b.stamp and a.lead_roll_pitch == b.lead_roll_pitch
        for sa, sb in zip(a.sweep + [a.panel_scan_1, a.panel_scan_2], b.sweep + [b.panel_scan_1, b.panel_scan_2]):
            np.testing.assert_array_equal(getattr(sa, "ranges", None), getattr(sb, "ranges", None))
    early = read_ahead(result.path, depth=1)
    assert next(early).index == expected[0].index
    assert len(_reader_children()) == 1
    early.close()  # the consumer leaves: the reader process must end, not linger
    assert not _reader_children()
    with pytest.raises(RecordingError, match="/nobody/scan is missing"):  # the child's error, raised here
        list(read_ahead(result.path, follower="nobody"))
    # Killed (as the OOM killer would) at every moment of sending, even halfway through a
    # cycle: no error is sent, and the mapper must neither wait forever nor take a torn cycle.
    for delay in (0.0, 0.01, 0.03, 0.1, 0.3):
        killed = read_ahead(result.path, depth=1)
        next(killed)
        time.sleep(delay)
        (pid,) = _reader_children()
        os.kill(pid, signal.SIGKILL)
        with pytest.raises(RecordingError, match="ended without finishing"):
            list(killed)
        assert not _reader_children()
