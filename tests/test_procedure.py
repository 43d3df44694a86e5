"""The platoon cycle (paper Sec. 3.1) drives any Robot; the simulated one keeps the formation."""

import numpy as np

from platoon_slam.config import validate
from platoon_slam.platoon.procedure import Motion, Phase, run
from platoon_slam.simulation.run import simulate
from platoon_slam.types import LaserScan


class ScriptedRobot:
    """A stand-in for a real robot driver: logs what the procedure asks of it."""

    def __init__(self, name, log):
        self.name, self.log = name, log

    def move(self, distance):
        self.log.append((self.name, "move", round(distance, 3)))

    def turn(self, angle):
        self.log.append((self.name, "turn", round(angle, 3)))

    def scan(self, tilt):
        self.log.append((self.name, "scan", round(tilt, 3)))
        return LaserScan(0.0, f"{self.name}/laser", -1.0, 0.01, 0.02, 4.0, np.ones(201), tilt)

    def read_imu(self):
        raise NotImplementedError

    def read_encoders(self):
        raise NotImplementedError


class TwoStepGuide:
    def __init__(self):
        self.steps = 2

    def lead_motion(self):
        if self.steps == 0:
            return None
        self.steps -= 1
        return Motion(0.1, 1.0)

    def follower_motion(self, index):
        return Motion(0.0, 0.9)

    def face_ahead(self, index):
        return -0.05


class PhaseLog(list):
    def phase(self, cycle, phase, robot, event):
        self.append((cycle, phase, robot, event))


def test_the_three_step_cycle_in_the_papers_order():
    log, phases = [], PhaseLog()
    robots = [ScriptedRobot("lead", log), ScriptedRobot("follower", log)]
    cycles = run(robots, TwoStepGuide(), phases, sweep_tilts=[0.0, 0.5])
    assert cycles == 3  # the start plus two lead steps
    cycle1 = log[log.index(("lead", "turn", 0.1)) :]
    assert cycle1[:9] == [
        ("lead", "turn", 0.1),
        ("lead", "move", 1.0),  # step 1: lead moves
        ("follower", "scan", 0.0),  # ... and the follower scans the panel
        ("follower", "turn", 0.0),
        ("follower", "move", 0.9),
        ("follower", "turn", -0.05),  # step 2
        ("follower", "scan", 0.0),  # ... and scans again
        ("lead", "scan", 0.0),
        ("lead", "scan", 0.5),  # step 3: the lead's 3D sweep
    ]
    starts = [(c, p) for c, p, _, e in phases if e == "start" and c == 1]
    assert starts == [
        (1, Phase.LEAD_MOVE),
        (1, Phase.FOLLOWER_SCAN_1),
        (1, Phase.FOLLOWER_MOVE),
        (1, Phase.FOLLOWER_SCAN_2),
        (1, Phase.LEAD_3D_SCAN),
    ]


def test_n_robot_chain_each_follower_measures_the_one_ahead():
    log, phases = [], PhaseLog()
    robots = [ScriptedRobot(n, log) for n in ("lead", "follower1", "follower2")]
    run(robots, TwoStepGuide(), phases, sweep_tilts=[0.0], max_cycles=1)
    order = [r for c, p, r, e in phases if c == 1 and e == "start" and p != Phase.LEAD_3D_SCAN]
    assert order == ["lead", "follower1", "follower1", "follower1", "follower2", "follower2", "follower2"]


def test_default_tube_keeps_the_formation(tmp_path):
    cfg = validate({"seed": 0})
    result = simulate(cfg, tmp_path / "tube.mcap")
    assert result.cycles == 37  # the paper's 37 scans over the 32 m tube
    log = result.platoon_log
    assert len(log) == 2 * (result.cycles - 1) + 1
    separations = np.array([e["separation_m"] for e in log])
    bearings = np.abs([e["bearing_deg"] for e in log])
    # In this tube the geometry allows the limits nearly everywhere; every miss is recorded.
    assert np.mean([e["within_limits"] for e in log]) >= 0.9
    assert np.mean(separations < 2.5) >= 0.95 and np.median(bearings) < 10
    assert all(e["panel_beams"] > 0 for e in log), "the follower lost sight of the panel"
    flagged = {id(e) for e in result.violations}
    for e in log:
        outside = e["separation_m"] >= 2.5 or abs(e["bearing_deg"]) >= 30 or abs(e["heading_difference_deg"]) >= 30
        assert (id(e) in flagged) == (outside or e["panel_beams"] == 0)


def test_hallway_loop_returns_to_the_start_and_records_the_corners(tmp_path):
    cfg = validate({"world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}})
    result = simulate(cfg, tmp_path / "hall.mcap")
    assert result.cycles == 85  # the paper's 85 lead scans
    from platoon_slam.datasets import Recording

    with Recording(result.path) as rec:
        lead = [m.pose.position for t, _, m in rec.ground_truth_messages(["/ground_truth/lead/pose"])]
    start, end = np.array([lead[0].x, lead[0].y]), np.array([lead[-1].x, lead[-1].y])
    assert np.linalg.norm(end - start) < 0.5
    # At the corners the follower sees the lead at a large angle: recorded, not hidden.
    big_angles = [e for e in result.platoon_log if abs(e["heading_difference_deg"]) > 20]
    assert big_angles, "no corner seen"


def test_three_robot_platoon_records_every_pair(tmp_path):
    cfg = validate({"world": {"type": "sandpit", "path_length": 8.0}, "platoon": {"robots": 3, "cycles": 3}})
    result = simulate(cfg, tmp_path / "three.mcap")
    assert {"/follower1/scan", "/follower2/scan", "/follower2/odom"} <= set(result.messages)
    pairs = {(e["observer"], e["target"]) for e in result.platoon_log}
    assert pairs == {("follower1", "lead"), ("follower2", "follower1")}
    assert all(e["panel_beams"] > 0 for e in result.platoon_log)
