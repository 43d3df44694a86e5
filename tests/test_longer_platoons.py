"""Platoons of more than two robots: every robot read, measured, estimated and written."""

import json

import numpy as np
import pytest

from platoon_slam import topics
from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.datasets.cycles import platoon_order
from platoon_slam.evaluation import metrics
from platoon_slam.evaluation.report import associate, evaluate, ground_truth_poses
from platoon_slam.formats import tum
from platoon_slam.geometry import se2, se3
from platoon_slam.mapper import map_recording
from platoon_slam.mapper.cycle import PlatoonMapper
from platoon_slam.outputs.platoon import write_outputs
from platoon_slam.simulation.run import simulate

from conftest import map_by_every_method

ROBOTS = ["lead", "follower1", "follower2"]


@pytest.fixture(scope="module")
def hallway3(tmp_path_factory):
    """Three robots round the hallway's first corner (seed 1: at cycle 14 the last follower's
    scans hold a panel-like face of the robot further ahead, 12 degrees off)."""
    path = tmp_path_factory.mktemp("three") / "three.mcap"
    simulate(validate({"seed": 1, "world": {"type": "hallway"}, "platoon": {"robots": 3, "cycles": 18}}), path)
    return path


@pytest.fixture(scope="module")
def mapped(hallway3, tmp_path_factory):
    return map_by_every_method(hallway3, tmp_path_factory)


def test_the_platoon_is_read_from_the_recordings_topics():
    scans = lambda *names: {topics.scan(n) for n in names}  # noqa: E731
    assert platoon_order(scans("lead", "follower")) == ["lead", "follower"]
    assert platoon_order(scans("lead", "follower1", "follower2", "follower3")) == [
        "lead",
        "follower1",
        "follower2",
        "follower3",
    ]
    assert platoon_order(scans("lead", "follower1", "follower3")) == ["lead", "follower1"]  # a gap ends it
    assert platoon_order(scans("lead", "husky2", "husky3"), "lead", "husky2") == ["lead", "husky2", "husky3"]
    assert platoon_order(scans("lead", "husky", "husky2"), "lead", "husky") == ["lead", "husky"]
    many = scans("lead", *(f"follower{i}" for i in range(1, 12)))
    assert len(platoon_order(many)) == 8  # the longest platoon read


def test_every_method_maps_every_robot(mapped):
    for method, (result, folder, report) in mapped.items():
        assert result.robots == ROBOTS, method
        assert report["robots"] == ROBOTS, method
        for robot in ROBOTS:
            stamps, poses = tum.read(folder / f"{robot}.tum", nanoseconds=True)
            assert len(poses) == len(result.cycles), (method, robot)
        assert json.loads((folder / "summary.json").read_text())["robots"] == ROBOTS
    for method, bound in (("graph", 0.02), ("platoon", 0.06), ("platoon-icp", 0.06)):
        report = mapped[method][2]
        for robot in ROBOTS:
            assert report[robot]["ate_rmse_m"] < bound, (method, robot, report[robot])
    # The wheels alone on sand: the last follower is where the panels placed it far better.
    assert mapped["odometry"][2]["follower2"]["ate_rmse_m"] > 3 * mapped["graph"][2]["follower2"]["ate_rmse_m"]


def test_the_followers_behind_measure_the_robot_ahead(hallway3, mapped):
    result = mapped["graph"][0]
    with Recording(hallway3) as rec:
        truth = {robot: ground_truth_poses(rec, robot) for robot in ROBOTS}
    stamps = np.array([c.stamp for c in result.cycles])
    true = {robot: [se3.planar(T) for T in associate(stamps, *truth[robot])] for robot in ROBOTS}
    errors, refused = [], 0
    for t, c in enumerate(result.cycles):
        m = c.measured.behind["follower2"]
        assert m.ahead == "follower1"
        refused += m.refused
        if m.T_2 is not None:
            errors.append(se2.to_xytheta(se2.inverse(se2.inverse(true["follower2"][t]) @ true["follower1"][t]) @ m.T_2))
        if t and m.T_1 is not None:  # from where it stood the cycle before
            seen = se2.inverse(true["follower2"][t - 1]) @ true["follower1"][t]
            errors.append(se2.to_xytheta(se2.inverse(seen) @ m.T_1))
    errors = np.abs(np.array(errors))
    assert len(errors) >= 2 * len(result.cycles) - 4  # nearly every panel found and kept
    # Not the face at the corner, 12 degrees off (cycle 14): none found there, or refused.
    assert errors[:, :2].max() < 0.04 and np.degrees(errors[:, 2].max()) < 1.0


def test_a_panel_further_ahead_is_not_taken_for_the_robot_aheads():
    """Only the lead's panel in view, 2 m on, where the robot ahead's should be 1 m on (it
    turned away round a bend): the pair's wide search takes it; a follower behind does not."""
    from platoon_slam.mapper.behind import BehindSteps
    from platoon_slam.platoon.meter import PanelMeter
    from platoon_slam.types import LaserScan

    cfg = MappingConfig()
    meter = PanelMeter(cfg)
    beyond = se2.from_xytheta(2.0, 0.05, 0.0)  # T_this_lead
    centre = (se2.inverse(meter.T_base_laser2d) @ beyond @ meter.T_base_panel2d)[:2, 2]
    half = np.array([0.0, cfg.panel.width / 2])
    angles = (np.arange(683) - 341) * 2 * np.pi / 1024
    hits = centre[0] / np.cos(angles)  # the face: the line x = centre x, facing the laser
    ranges = np.where(np.abs(hits * np.sin(angles) - centre[1]) <= half[1], hits, np.inf)
    scan = LaserScan(0.0, "laser", float(angles[0]), 2 * np.pi / 1024, 0.02, 4.0, ranges)
    expected = se2.from_xytheta(1.0, 0.0, 0.0)
    wide = meter.measure(scan, expected)
    assert wide is not None and abs(wide[0, 2] - 2.0) < 0.02  # the pair's search: the panel 2 m on
    behind = BehindSteps(cfg, meter, ["lead", "follower1", "follower2"], wheels_only=False)
    assert behind._measure(scan, expected) is None


def test_a_false_panel_behind_is_refused_and_the_follower_dead_reckoned(hallway3):
    from platoon_slam.datasets.cycles import read_cycles

    mapper = PlatoonMapper(MappingConfig(follower="follower1"), behind=["follower2"])
    measure, off = mapper.behind.meter.measure, se2.from_xytheta(0.3, 0.0, np.radians(10.0))
    with Recording(hallway3) as rec:
        cycles = list(read_cycles(rec, "lead", "follower1", ["follower2"]))
        truth = ground_truth_poses(rec, "follower2")
    estimates = []
    for cycle in cycles[:9]:
        falsified = cycle.behind["follower2"].panel_scan_2 if cycle.index == 6 else None

        def wrong(scan, predicted, widen=True):
            T = measure(scan, predicted, widen)
            return T @ off if scan is falsified and T is not None else T

        mapper.behind.meter.measure = wrong
        estimates.append(mapper.process(cycle))
    m = estimates[6].measured.behind["follower2"]
    assert m.refused == 1 and m.T_2 is None and m.T_1 is not None
    true = [se3.planar(T) for T in associate(np.array([c.stamp for c in estimates]), *truth)]
    step = se2.inverse(estimates[5].poses.behind["follower2"]) @ estimates[6].poses.behind["follower2"]
    error = se2.to_xytheta(se2.inverse(se2.inverse(true[5]) @ true[6]) @ step)
    assert np.hypot(*error[:2]) < 0.15  # dead reckoned, not 0.3 m off


def test_the_outputs_show_every_robot(mapped):
    from platoon_slam.viewer import page_data

    _, folder, _ = mapped["graph"]
    with Recording(folder / "poses.mcap") as rec:
        names = set(rec.topics())
    assert {f"/platoon_slam/{robot}/pose" for robot in ROBOTS} <= names
    lines = [line for line in page_data(folder)["lines"] if line["group"] == "trajectories"]
    assert [line["name"] for line in lines] == ROBOTS
    assert len({tuple(line["rgba"]) for line in lines}) == len(ROBOTS)  # told apart


@pytest.mark.parametrize("lost", ["follower2", "follower1"])
def test_a_follower_lost_midway_ends_the_platoon_there_and_the_rest_is_mapped(hallway3, mapped, lost, tmp_path):
    from platoon_slam.simulation.faults import FaultPlan, inject

    faulty = tmp_path / "lost.mcap"
    plan = FaultPlan(panel_dropout=0.0, corrupt_scan=0.0, slip_bursts=0, lost_robot=lost, lost_at=0.5)
    at = inject(hallway3, faulty, plan)["lost_robot"][0]
    gone = ROBOTS[ROBOTS.index(lost) :]  # it and the robots behind it, cut off
    with Recording(faulty) as rec:
        late = [
            (topic, msg)
            for topic, _, msg in rec.messages([topics.PHASE, *(topics.scan(r) for r in ROBOTS)])
            if topic != topics.PHASE or json.loads(msg.data)["cycle"] >= at
        ]
        kept = sum(1 for _ in rec.ground_truth_messages([topics.gt_pose(lost)]))
    with Recording(hallway3) as rec:
        assert kept == sum(1 for _ in rec.ground_truth_messages([topics.gt_pose(lost)]))  # the truth stays whole
    phases = [json.loads(msg.data) for topic, msg in late if topic == topics.PHASE]
    assert phases and not any(p["robot"] in gone for p in phases)
    result = map_recording(faulty, MappingConfig())
    folder = tmp_path / "map"
    write_outputs(result, folder)
    report = evaluate(hallway3, folder)
    assert json.loads((folder / "summary.json").read_text())["robots_lost"] == {r: at for r in gone}
    for robot in ROBOTS:
        expected = at if robot in gone else len(result.cycles)
        assert report[robot]["poses"] == expected, robot
        # The lead alone after the loss of the first follower: its registrations without the panels.
        bound = 0.05 if robot == "lead" and lost == "follower1" else 0.02
        assert report[robot]["ate_rmse_m"] < bound, (robot, report[robot])
    with Recording(hallway3) as rec:
        truth = ground_truth_poses(rec, "lead")

    def error_at_loss(run):  # the lead's error at the last cycle before the loss, from the start
        stamps, poses = run.trajectory("lead")
        return metrics.end_error(poses[:at], associate(stamps[:at] * 1e-9, *truth))

    before = error_at_loss(mapped["graph"][0])  # the same recording without the loss
    assert error_at_loss(result) < max(1.25 * before, before + 0.005)  # what was mapped up to it is kept


@pytest.fixture(scope="module")
def all_sweeping(tmp_path_factory):
    path = tmp_path_factory.mktemp("all") / "all.mcap"
    spec = {"seed": 2, "world": {"type": "hallway"}, "platoon": {"robots": 3, "cycles": 8, "sweepers": "all"}}
    simulate(validate(spec), path)
    return path


def test_the_followers_sweeps_are_tied_to_the_leads_and_mapped(all_sweeping, tmp_path):
    from platoon_slam.mapper.follower_sweeps import FollowerSweeps

    result = map_recording(all_sweeping, MappingConfig())
    with Recording(all_sweeping) as rec:
        truth = {robot: ground_truth_poses(rec, robot) for robot in ROBOTS}
    stamps = np.array([c.stamp for c in result.cycles])
    true = {robot: associate(stamps, *truth[robot]) for robot in ROBOTS}
    errors = []
    for t, c in enumerate(result.cycles):
        for robot, ties in c.measured.sweep_ties.items():
            for tie in ties:
                seen = se3.inverse(true["lead"][tie.earlier]) @ true[robot][t]  # the lead's sweep, then
                d = se3.inverse(seen) @ tie.registration.T
                errors.append((np.linalg.norm(d[:3, 3]), np.degrees(np.linalg.norm(se3.log(d)[3:]))))
    errors = np.array(errors)
    assert len(errors) >= 0.75 * 2 * 2 * len(result.cycles)  # each follower's sweep to two of the lead's
    # As good as the lead's own registrations of its sweep to the one before (a corridor's walls
    # let both slide along it: a hallway's median is a centimetre), held loosely where they slide
    # by the neighbourhood fits that replace both.
    own = []
    for t, c in enumerate(result.cycles[1:], start=1):
        if c.measured.reg3d is not None:
            d = se3.inverse(se3.inverse(true["lead"][t - 1]) @ true["lead"][t]) @ c.measured.reg3d.T
            own.append(np.linalg.norm(d[:3, 3]))
    assert np.median(errors[:, 0]) < 1.5 * np.median(own) and np.median(errors[:, 1]) < 0.1
    report = {}
    with Recording(all_sweeping) as rec:
        for robot in ROBOTS:
            stamps, poses = result.trajectory(robot)
            report[robot] = metrics.ate_rmse(poses, associate(stamps * 1e-9, *ground_truth_poses(rec, robot)))
    assert max(report.values()) < 0.02, report
    original = FollowerSweeps.tie
    try:  # the same recording with the followers' sweeps left out: a smaller map
        FollowerSweeps.tie = lambda self, *args: None
        lead_only = map_recording(all_sweeping, MappingConfig())
    finally:
        FollowerSweeps.tie = original
    assert len(result.cloud) > 1.2 * len(lead_only.cloud)


def test_every_robot_sweeps_where_asked_and_each_sweep_is_read(tmp_path):
    from platoon_slam import mounts
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.evaluation.report import world_of
    from platoon_slam.sensors import tilt_scan

    path = tmp_path / "all.mcap"
    cfg = validate({"seed": 2, "world": {"type": "hallway"}, "platoon": {"robots": 3, "cycles": 2, "sweepers": "all"}})
    simulate(cfg, path)
    T_base_tilt = mounts.T_base_tilt(cfg.platform)
    with Recording(path) as rec:
        cycles = list(read_cycles(rec, "lead", "follower1", ["follower2"]))
        surface = metrics.Surface(world_of(rec).mesh)
        truth = {robot: ground_truth_poses(rec, robot) for robot in ROBOTS}
    assert len(cycles) == 3
    for c in cycles:
        assert sorted(c.follower_sweeps) == ["follower1", "follower2"]
        for robot, sweep in c.follower_sweeps.items():
            tilts, lead = np.array([s.tilt for s in sweep]), np.array([s.tilt for s in c.sweep])
            assert len(tilts) == len(lead) and np.abs(tilts - lead).max() < np.radians(0.5)  # the lead's steps
            T = associate(np.array([sweep[0].stamp]), *truth[robot])[0]  # it stands still through it
            laser = (T @ T_base_tilt)[:3, 3]
            cloud = se3.transform_points(T, tilt_scan.sweep_to_base(sweep, T_base_tilt))
            on = surface.nearest(cloud)[0]
            assert np.median(on) < 0.01 and np.mean(on < 0.05) > 0.8, (c.index, robot)  # the walls (and robots)
            assert np.linalg.norm(cloud - laser, axis=1).max() < 4.1  # within the laser's reach
    pair = validate({"seed": 2, "world": {"type": "hallway"}, "platoon": {"robots": 3, "cycles": 2}})
    simulate(pair, tmp_path / "lead.mcap")
    with Recording(tmp_path / "lead.mcap") as rec:
        assert not any(c.follower_sweeps for c in read_cycles(rec, "lead", "follower1", ["follower2"]))
