"""The paper's method end to end on short simulated runs, against ground truth."""

import json

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from platoon_slam import topics
from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.datasets.cycles import read_cycles
from platoon_slam.errors import RecordingError
from platoon_slam.formats import pointcloud, tum
from platoon_slam.outputs.platoon import summary, write_outputs
from platoon_slam.mapper import PlatoonMapper, map_recording
from platoon_slam.geometry.se3 import planar
from platoon_slam.simulation.run import simulate

from conftest import map_by_every_method


@pytest.fixture(scope="module")
def tube(tmp_path_factory):
    path = tmp_path_factory.mktemp("tube") / "tube.mcap"
    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 14.0}}), path)
    return path


@pytest.fixture(scope="module")
def results(tube, tmp_path_factory):
    mapped = map_by_every_method(tube, tmp_path_factory)
    return {method: (result, report) for method, (result, _, report) in mapped.items()}


def test_platoon_beats_odometry_on_sand(results):
    odo = results["odometry"][1]["lead"]
    platoon = results["platoon"][1]["lead"]
    full = results["platoon-icp"][1]["lead"]
    # Wheel odometry on sand overstates the path by tens of percent; the platoon does not.
    assert odo["path_m"] > 1.15 * odo["true_path_m"]
    assert abs(platoon["path_error_m"]) < 0.05 * platoon["true_path_m"]
    assert abs(full["path_error_m"]) < 0.05 * full["true_path_m"]
    assert platoon["end_error_m"] < 0.5 * odo["end_error_m"]
    assert full["end_error_m"] < 0.5 * odo["end_error_m"]
    # Stated tolerance for this 12 m run: 4 % of the path (the paper's hallway: 0.8 %).
    assert full["end_error_m"] < 0.04 * full["true_path_m"]


def test_every_cycle_is_mapped_and_panels_found(results):
    result, _ = results["platoon-icp"]
    assert [c.index for c in result.cycles] == list(range(len(result.cycles)))
    assert sum(c.measured.panel_1 for c in result.cycles[1:]) >= 0.8 * (len(result.cycles) - 1)
    assert sum(c.measured.icp_used for c in result.cycles) >= 0.6 * (len(result.cycles) - 1)


def test_map_lies_on_the_tube_walls(results):
    report = results["platoon-icp"][1]
    # The planar method ignores the floor's up to 0.5 m elevation change: stated tolerance.
    assert report["map"]["median_m"] < 0.2


def test_graph_map_within_three_laser_sigmas_of_the_walls(results):
    # Issue 3's map target: median distance to the true surface <= 3 x the laser's noise at
    # 2 m (URG-04LX fit: 1.0 mm + 1.2 mm/m). Fitted as one rigid body the map meets it; anchored
    # at the start it also carries the tilt of the IMUs' common bias, stated tolerance 2 cm.
    three_sigma = 3 * (1.0e-3 + 1.2e-3 * 2.0)
    report = results["graph"][1]
    assert report["map_fitted"]["median_m"] < three_sigma
    assert report["map"]["median_m"] < 0.02
    assert report["map_fitted"]["median_m"] <= report["map"]["median_m"]


def test_outputs_are_readable(results, tmp_path):
    result, report = results["platoon-icp"]
    folder = tmp_path / "out"
    paths = write_outputs(result, folder)
    assert all(p.resolve().parent == folder.resolve() for p in paths.values())
    assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in paths.values())  # no partial files left
    stamps, poses = tum.read(paths["lead_tum"])
    assert len(stamps) == len(result.cycles)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)  # the map frame is the lead's start
    cloud = pointcloud.read_ply(paths["map_ply"])
    np.testing.assert_allclose(cloud, pointcloud.read_pcd(paths["map_pcd"]))
    assert len(cloud) == len(result.cloud)
    summary = json.loads(paths["summary"].read_text())
    assert summary["method"] == "platoon-icp" and summary["cycles"] == len(result.cycles)
    with Recording(paths["poses_mcap"]) as rec:
        assert rec.topics()["/platoon_slam/lead/pose"].count == len(result.cycles)


def test_the_graph_is_written_as_g2o_that_gtsam_reads(results, tmp_path):
    import gtsam

    from platoon_slam.datasets import g2o
    from platoon_slam.platoon.error_model import panel_sigmas

    result, _ = results["graph"]  # the 6-DoF graph
    paths = write_outputs(result, tmp_path / "out")
    graph = g2o.read(paths["graph_g2o"])
    cycles = len(result.cycles)
    assert sorted(graph.poses) == list(range(2 * cycles))
    _, lead = tum.read(paths["lead_tum"])
    np.testing.assert_allclose(np.array([graph.poses[2 * t] for t in range(cycles)]), lead, atol=1e-6)
    # Cycle 0's step-2 panel factor: follower (1) -> lead (0), the planar measurement, and the
    # information of the panel's sigmas in g2o's order (translation; quaternion vector = angle / 2).
    panel = next(e for e in graph.edges if (e.i, e.j) == (1, 0))
    c, cfg = result.cycles[0], result.config.graph
    np.testing.assert_allclose(planar(panel.measurement), c.measured.T_F_L_2, atol=1e-9)
    position, heading = panel_sigmas(cfg.panel, c.measured.T_F_L_2)
    tilt = np.radians(cfg.panel.sigma_tilt_deg)
    expected = 1 / np.square([position, position, cfg.panel.sigma_z_m, tilt / 2, tilt / 2, heading / 2])
    np.testing.assert_allclose(np.diag(panel.information), expected, rtol=1e-6)
    factors, values = gtsam.readG2o(str(paths["graph_g2o"]), True)
    assert values.size() == 2 * cycles and factors.size() == len(graph.edges)


def _strip_ground_truth(src, dst):
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(src) as reader:
        writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = {}
        for conn in reader.connections:
            if not topics.is_ground_truth(conn.topic):
                conns[conn.id] = writer.add_connection(conn.topic, conn.msgtype, typestore=store)
        for conn, stamp, raw in reader.messages():
            if conn.id in conns:
                writer.write(conns[conn.id], stamp, raw)
        writer.close()


def test_mapping_never_reads_ground_truth(tube, results, tmp_path):
    _strip_ground_truth(tube, tmp_path / "stripped")
    with Recording(tmp_path / "stripped") as rec:
        assert not rec.ground_truth_topics()
    stripped = map_recording(tmp_path / "stripped", MappingConfig())  # the default method: graph
    full, _ = results["graph"]
    np.testing.assert_array_equal(stripped.cloud, full.cloud)
    for a, b in zip(stripped.cycles, full.cycles):
        np.testing.assert_array_equal(a.poses.T3_world_lead, b.poses.T3_world_lead)


def test_streaming_equals_batch(tube, results):
    mapper = PlatoonMapper(MappingConfig(method="platoon-icp"))  # graph optimises after the stream
    with Recording(tube) as rec:
        streamed = [mapper.process(c) for c in read_cycles(rec)]
    batch, _ = results["platoon-icp"]
    for a, b in zip(streamed, batch.cycles):
        np.testing.assert_array_equal(a.poses.T_world_follower, b.poses.T_world_follower)


def test_background_registration_equals_registering_in_turn(tube, results):
    """map_recording registers the sweeps on worker threads; the streaming mapper one at a
    time: every registration the same, bit for bit."""
    mapper = PlatoonMapper(MappingConfig())
    with Recording(tube) as rec:
        streamed = [mapper.process(c) for c in read_cycles(rec)]
    batch, _ = results["graph"]
    assert sum(c.measured.reg3d is not None for c in streamed) == len(streamed) - 1
    for a, b in zip(streamed[1:], batch.cycles[1:]):
        np.testing.assert_array_equal(a.measured.reg3d.T, b.measured.reg3d.T)
        np.testing.assert_array_equal(a.measured.reg3d.information, b.measured.reg3d.information)
        assert a.measured.reg3d_used == b.measured.reg3d_used


@pytest.mark.timeout(300)
def test_a_failed_sweep_preparation_is_raised_not_waited_on(tube, monkeypatch):
    """Each background task prepares its sweep and then waits for the previous one's: when a
    preparation fails, the error reaches the mapper and the next task does not wait forever."""
    from platoon_slam.registration.icp3d import Cloud3D

    prepare, calls = Cloud3D.prepare.__func__, []

    def failing(cls, points, cfg, workers=-1):
        calls.append(len(points))
        if len(calls) == 3:
            raise MemoryError("injected")
        return prepare(cls, points, cfg, workers)

    monkeypatch.setattr(Cloud3D, "prepare", classmethod(failing))
    mapper = PlatoonMapper(MappingConfig(), background=True)
    with Recording(tube) as rec, pytest.raises(MemoryError, match="injected"):
        for cycle in read_cycles(rec):
            mapper.process(cycle)
    with pytest.raises(MemoryError, match="injected"):  # the next cycle's task: failed, not waiting
        mapper.finish()
    assert len(calls) > 3


def _lead_steps(tube, cfg, falsify=None):
    """Each cycle's estimate and the lead's step error (m) against ground truth, with the
    step-1 panel measurement of cycle ``falsify[0]`` replaced by ``falsify[1]`` applied to it."""
    from platoon_slam.evaluation.report import associate, ground_truth_poses

    mapper = PlatoonMapper(cfg)
    meter = mapper.steps.meter  # the follower's panel measurements
    measure = meter.measure
    estimates, errors = [], []
    with Recording(tube) as rec:
        truth = ground_truth_poses(rec, "lead")
        cycles = list(read_cycles(rec))
    for cycle in cycles:
        if falsify is not None and cycle.index == falsify[0]:

            def wrong(scan, predicted, cycle=cycle):
                T = measure(scan, predicted)
                return T @ falsify[1] if scan is cycle.panel_scan_1 and T is not None else T

            meter.measure = wrong
        estimates.append(mapper.process(cycle))
        meter.measure = measure
    for a, b in zip(estimates, estimates[1:]):
        true = planar(
            np.linalg.inv(associate(np.array([a.stamp]), *truth)[0]) @ associate(np.array([b.stamp]), *truth)[0]
        )
        errors.append(float(np.hypot(*(np.linalg.inv(a.poses.T_world_lead) @ b.poses.T_world_lead - true)[:2, 2])))
    return estimates, errors


def test_a_panel_detection_the_gyro_contradicts_is_refused(tube):
    # A flat wall patch taken for the panel by the wide gate (sloped tube, seed 1): 1 m and
    # 20 degrees off. Refused, the lead's step comes from dead reckoning, well inside 0.3 m;
    # let through, the step is as wrong as the detection. No true detection is refused.
    import math

    from platoon_slam.geometry import se2

    false = (6, se2.from_xytheta(0.8, 0.6, math.radians(20.0)))
    estimates, errors = _lead_steps(tube, MappingConfig(method="platoon"), false)
    assert estimates[6].measured.T_F_L_1 is None and [e.faults.panels_refused for e in estimates].count(1) == 1
    assert sum(e.faults.panels_refused for e in estimates) == 1
    assert errors[5] < 0.3
    let_through, errors_unchecked = _lead_steps(
        tube, MappingConfig(method="platoon", detector={"max_turn_sigmas": 1e6}), false
    )
    assert let_through[6].measured.T_F_L_1 is not None and errors_unchecked[5] > 0.8
    assert sum(e.faults.panels_refused for e in _lead_steps(tube, MappingConfig(method="platoon"))[0]) == 0


def test_recording_without_needed_topics(tmp_path):
    path = tmp_path / "pit.mcap"
    simulate(validate({"world": {"type": "sandpit", "path_length": 5.0}, "platoon": {"cycles": 1}}), path)
    with pytest.raises(RecordingError, match="/nobody/scan is missing"):
        map_recording(path, MappingConfig(follower="nobody"))


def _copy_edited(src, dst, edit):
    """A copy of a bag with each message as edit(topic, index, message) returns it (None: left out)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    counts = {}
    with Reader(src) as reader:
        writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            k = counts.get(conn.topic, 0)
            counts[conn.topic] = k + 1
            msg = edit(conn.topic, k, store.deserialize_cdr(raw, conn.msgtype))
            if msg is not None:
                writer.write(conns[conn.id], stamp, store.serialize_cdr(msg, conn.msgtype))
        writer.close()


def _copy_without(src, dst, drop):
    """A copy of a bag without the messages for which drop(topic, index) is true."""
    _copy_edited(src, dst, lambda topic, k, msg: None if drop(topic, k) else msg)


def test_missing_tilt_readings_drop_their_scans(tube, tmp_path, caplog):
    _copy_without(tube, tmp_path / "gaps", lambda topic, k: topic == topics.tilt("lead") and k % 7 == 3)
    with Recording(tmp_path / "gaps") as rec:
        cycles = list(read_cycles(rec))
    dropped = sum(c.skipped_scans.get("no tilt reading", 0) for c in cycles)
    assert dropped == len(range(3, 25 * len(cycles), 7))
    assert all(len(c.sweep) + sum(c.skipped_scans.values()) == 25 for c in cycles)
    caplog.clear()
    result = map_recording(tmp_path / "gaps", MappingConfig())  # reads in a child process ...
    assert len(result.cycles) == len(cycles)
    warned = [r for r in caplog.records if "has no tilt reading" in r.getMessage()]
    assert len(warned) == dropped  # ... whose warnings reach this process's logging
    assert summary(result)["sweep_scans_skipped"] == {"no tilt reading": dropped}


def test_scans_stamped_out_of_order_are_left_out_and_counted(tube, tmp_path):
    def back_in_time(topic, k, msg):
        if topic == topics.scan("lead") and k % 25 == 10:  # the 11th scan of each sweep: 5 s early
            msg.header.stamp.sec -= 5
        return msg

    _copy_edited(tube, tmp_path / "late", back_in_time)
    with Recording(tube) as rec:
        clean = list(read_cycles(rec))
    with Recording(tmp_path / "late") as rec:
        cycles = list(read_cycles(rec))
    assert [c.skipped_scans for c in cycles] == [{"out of order": 1}] * len(clean)
    assert all(len(c.sweep) == len(k.sweep) - 1 for c, k in zip(cycles, clean))
    result = map_recording(tmp_path / "late", MappingConfig(method="platoon"))
    assert summary(result)["sweep_scans_skipped"] == {"out of order": len(clean)}


def test_cycle_numbers_going_back_are_an_error_naming_the_topic(tube, tmp_path):
    def repeat_cycle_zero(topic, k, msg):
        if topic == topics.PHASE and json.loads(msg.data)["cycle"] == 2:
            msg.data = msg.data.replace('"cycle": 2', '"cycle": 0')
        return msg

    _copy_edited(tube, tmp_path / "back", repeat_cycle_zero)
    with (
        Recording(tmp_path / "back") as rec,
        pytest.raises(RecordingError, match=r"/platoon/phase at .* cycle 0 after cycle 1"),
    ):
        list(read_cycles(rec))


def test_unusable_ranges_do_not_break_mapping(tube, tmp_path):
    # Every follower scan with NaNs, zeros and infs sprinkled in: the panel is still found.
    from platoon_slam.platoon.panel import detect

    with Recording(tube) as rec:
        scans = list(rec.laser_scans("follower"))
    rng = np.random.default_rng(0)
    found = 0
    for scan in scans:
        r = scan.ranges.copy()
        idx = rng.choice(len(r), 30, replace=False)
        r[idx[:10]], r[idx[10:20]], r[idx[20:]] = np.nan, 0.0, np.inf
        found += detect(r, scan.angles, 0.40) is not None
    assert found >= 0.9 * len(scans)


def test_panel_never_seen_is_a_clear_error(tube):
    # Expecting a 1.2 m panel, the detector finds none at the start: no silent zero.
    cfg = MappingConfig(panel={"width": 1.2})
    with pytest.raises(RecordingError, match="panel is not in the follower's first scan"):
        map_recording(tube, cfg)


def test_a_failure_mid_run_keeps_what_was_mapped(tube, tmp_path):
    # Odometry vanishes after a few cycles: the odometry method stops, the cycles before stay.
    _copy_without(tube, tmp_path / "cut", lambda topic, k: topic == topics.odom("lead") and k > 500)
    result = map_recording(tmp_path / "cut", MappingConfig(method="odometry"))
    assert result.stopped and "no wheel odometry" in result.stopped
    assert 2 <= len(result.cycles) < 15 and len(result.cloud) > 0


def test_the_fused_graph_is_not_worse_than_the_paper_method(results):
    graph, paper = results["graph"][1]["lead"], results["platoon-icp"][1]["lead"]
    assert graph["ate_rmse_m"] <= 1.2 * paper["ate_rmse_m"]
    assert graph["rpe_1m_rmse_m"] <= 1.2 * paper["rpe_1m_rmse_m"]
    assert results["graph"][1]["map"]["median_m"] <= 1.2 * results["platoon-icp"][1]["map"]["median_m"]


def test_online_form_follows_the_batch_optimum(tube):
    """iSAM2 one cycle at a time ends where the batch graph does, and a snapshot of the map
    and poses can be taken at any cycle."""
    mapper = PlatoonMapper(MappingConfig(), online=True)
    returned = []
    with Recording(tube) as rec:
        for i, cycle in enumerate(read_cycles(rec)):
            returned.append(mapper.process(cycle))
            if i == 3:
                snap = mapper.snapshot()
                assert len(snap.lead) == len(snap.follower) == len(snap.stamps) == 4 and len(snap.cloud) > 1000
                np.testing.assert_array_equal(snap.lead[-1], returned[-1].poses.T3_world_lead)
    batch = map_recording(tube, MappingConfig())
    for a, b in zip(returned, batch.cycles):  # the returned estimates were updated in place
        assert np.linalg.norm(a.poses.T3_world_lead[:3, 3] - b.poses.T3_world_lead[:3, 3]) < 0.1
    with pytest.raises(ValueError, match="6-DoF"):
        PlatoonMapper(MappingConfig(method="platoon-icp"), online=True)


def test_the_online_window_freezes_poses_that_leave_it_and_stays_near_the_batch_optimum(tube):
    """A fixed-lag window of 4 cycles: a cycle's pose no longer changes once 4 newer ones are
    in, and the run still ends near the batch graph's poses (which see every measurement)."""
    from platoon_slam.config import GraphConfig

    mapper = PlatoonMapper(MappingConfig(graph=GraphConfig(online_window=4)), online=True)
    returned, left_at = [], {}
    with Recording(tube) as rec:
        for cycle in read_cycles(rec):
            returned.append(mapper.process(cycle))
            if len(returned) > 5:
                old = returned[-6]  # out of the window after this cycle
                left_at.setdefault(old.index, old.poses.T3_world_lead.copy())
    assert len(left_at) >= 5
    for c in returned:
        if c.index in left_at:
            np.testing.assert_array_equal(c.poses.T3_world_lead, left_at[c.index])
    batch = map_recording(tube, MappingConfig())
    worst = max(
        np.linalg.norm(a.poses.T3_world_lead[:3, 3] - b.poses.T3_world_lead[:3, 3])
        for a, b in zip(returned, batch.cycles)
    )
    assert worst < 0.1


RENAMED = {
    "/lead/scan": "/husky1/front_laser",
    "/lead/tilt": "/husky1/joint_states",
    "/lead/imu": "/husky1/imu/data",
    "/lead/odom": "/husky1/odometry/filtered",
    "/follower/scan": "/husky2/front_laser",
    "/follower/tilt": "/husky2/joint_states",
    "/follower/imu": "/husky2/imu/data",
    "/follower/odom": "/husky2/odometry/filtered",
    "/platoon/phase": "/mission/phase",
}


def _as_ros1_bag(source, target):
    """The recording as a real ROS 1 platoon might have recorded it: a .bag, its own topic names."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer as Writer1

    ros1 = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([source]) as reader, Writer1(target) as writer:
        conns = {}
        for conn, stamp, raw in reader.messages([c for c in reader.connections if c.topic in RENAMED]):
            if conn.topic not in conns:
                conns[conn.topic] = writer.add_connection(RENAMED[conn.topic], conn.msgtype, typestore=ros1)
            writer.write(conns[conn.topic], stamp, reader.typestore.cdr_to_ros1(raw, conn.msgtype))


def test_a_ros1_bag_with_its_own_topic_names_maps_with_only_a_topic_map(tube, results, tmp_path):
    bag = tmp_path / "husky.bag"
    _as_ros1_bag(tube, bag)
    with pytest.raises(RecordingError, match="topic /platoon/phase is missing.*needs a topic map"):  # without the map
        map_recording(bag)
    result = map_recording(bag, MappingConfig(topics=RENAMED))
    for a, b in zip(result.cycles, results["graph"][0].cycles, strict=True):
        np.testing.assert_allclose(a.poses.T_world_lead, b.poses.T_world_lead, atol=1e-9)
    wrong = {**RENAMED, "/lead/scan": "/husky1/scan"}
    with pytest.raises(RecordingError, match=r"the topic map names /husky1/scan \(as /lead/scan\), which is not in"):
        map_recording(bag, MappingConfig(topics=wrong))


def test_the_same_recording_and_configuration_give_the_same_files_bit_for_bit(tube, tmp_path):
    # The graph method registers sweeps on background threads and reads in a child process:
    # neither may change a single byte. Only summary.json's timings differ between runs.
    runs = []
    for k in range(2):
        folder = tmp_path / f"run{k}"
        write_outputs(map_recording(tube, MappingConfig()), folder)
        summary_json = json.loads((folder / "summary.json").read_text())
        timings = [key for key in summary_json if key.startswith("seconds")]
        assert timings, "summary.json has timings to leave out"
        runs.append(
            (
                {p.name: p.read_bytes() for p in folder.iterdir() if p.name != "summary.json"},
                {key: v for key, v in summary_json.items() if key not in timings},
            )
        )
    assert runs[0][0].keys() == runs[1][0].keys() and len(runs[0][0]) >= 8
    for name in runs[0][0]:
        assert runs[0][0][name] == runs[1][0][name], name
    assert runs[0][1] == runs[1][1]


def test_snapshots_from_another_thread_while_mapping_online(tube):
    import threading

    mapper = PlatoonMapper(MappingConfig(), online=True)
    snaps, done = [], threading.Event()

    def watch():
        while not done.is_set():
            snaps.append(mapper.snapshot())

    watcher = threading.Thread(target=watch)
    with Recording(tube) as rec:
        cycles = read_cycles(rec)
        mapper.process(next(cycles))
        watcher.start()
        returned = [mapper.process(cycle) for cycle in cycles]
    done.set()
    watcher.join()
    sizes = [len(s.lead) for s in snaps]
    assert len(set(sizes)) >= 3 and sizes == sorted(sizes)  # taken all along, never going back
    assert all(np.isfinite(s.lead).all() and len(s.cloud) for s in snaps)
    final = mapper.snapshot()
    np.testing.assert_array_equal(final.lead[-1], returned[-1].poses.T3_world_lead)
