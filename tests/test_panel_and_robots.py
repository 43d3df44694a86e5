"""The simulated robots: panel visibility against analytic geometry, terrain contact, slip, IMU."""

import math

import numpy as np
import pytest
import trimesh
from conftest import exact_laser, plane_world

from platoon_slam import mounts
from platoon_slam.config import SimulationConfig
from platoon_slam.geometry import rotations, se3
from platoon_slam.formats.bag_writer import BagRecorder
from platoon_slam.simulation.simulator import PlatoonSimulator


def _sim(tmp_path, world, **cfg_overrides):
    cfg = SimulationConfig(laser=exact_laser(), **cfg_overrides)
    rec = BagRecorder(tmp_path / "run.mcap").__enter__()
    return PlatoonSimulator(cfg, world, rec, np.random.SeedSequence(0)), rec


def _panel_expectation(sim, T_world_laser):
    """Ranges along each beam to the panel's rear face, by ray-rectangle intersection."""
    cfg = sim.cfg
    T_world_panel = sim.robots[0].T_world_base @ mounts.T_base_panel(cfg.panel)
    rear = T_world_panel @ se3.from_rt(np.eye(3), (-0.005, 0, 0))  # the face toward the follower
    normal, centre = rear[:3, 0], rear[:3, 3]
    angles = sim.robots[1].laser.angles
    dirs = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)]) @ T_world_laser[:3, :3].T
    origin = T_world_laser[:3, 3]
    with np.errstate(divide="ignore"):
        t = ((centre - origin) @ normal) / (dirs @ normal)  # where each beam crosses the plane
    hit = origin + t[:, None] * dirs
    local = (hit - centre) @ rear[:3, :3]
    inside = (t > 0) & (np.abs(local[:, 1]) < cfg.panel.width / 2) & (np.abs(local[:, 2]) < cfg.panel.height / 2)
    return np.where(inside, t, np.nan), local, t


@pytest.mark.parametrize("lead_pose", [(1.6, 0.0, 0.0), (1.4, 0.35, 0.3), (2.2, -0.5, -0.4)])
def test_follower_scan_contains_the_panel_where_geometry_says(tmp_path, lead_pose):
    sim, rec = _sim(tmp_path, plane_world())
    sim.place(0, *lead_pose, 0.0)
    sim.place(1, 0.0, 0.0, 0.0, 0.0)
    scan = sim.scan(1, 0.0)
    T_world_laser = sim.laser_pose(sim.robots[1])
    expected, local, t_plane = _panel_expectation(sim, T_world_laser)
    on_panel = np.isfinite(expected)
    # Beams well inside the panel's outline see it at the analytic range.
    interior = on_panel & (np.abs(local[:, 1]) < sim.cfg.panel.width / 2 - 0.01)
    assert interior.sum() >= 10
    np.testing.assert_allclose(scan.ranges[interior], expected[interior], atol=1e-3)
    # Beams off the panel do not stop at its plane: they pass by or hit the body behind it.
    off = ~on_panel & np.isfinite(scan.ranges)
    assert np.all(np.abs(scan.ranges[off] - t_plane[off]) > 0.005)
    assert sim.platoon_log[-1]["panel_beams"] == pytest.approx(on_panel.sum(), abs=2)
    rec.__exit__(None, None, None)


def test_an_obstacle_occludes_part_of_the_panel(tmp_path):
    # A post between the robots, covering the left part of the panel.
    post = trimesh.creation.box(
        extents=(0.05, 0.1, 2.0), transform=trimesh.transformations.translation_matrix((0.8, 0.08, 1.0))
    )
    sim, rec = _sim(tmp_path, plane_world(extra=[post]))
    sim.place(0, 1.8, 0.0, 0.0, 0.0)
    sim.place(1, 0.0, 0.0, 0.0, 0.0)
    scan = sim.scan(1, 0.0)
    expected, _, _ = _panel_expectation(sim, sim.laser_pose(sim.robots[1]))
    angles = sim.robots[1].laser.angles
    laser_xy = sim.laser_pose(sim.robots[1])[:2, 3]
    # Beams whose bearing crosses the post (y in 0.03..0.13 at x = 0.775 m) stop there.
    y_at_post = laser_xy[1] + np.tan(angles) * (0.775 - laser_xy[0])
    blocked = np.isfinite(expected) & (y_at_post > 0.035) & (y_at_post < 0.125)
    visible = np.isfinite(expected) & ((y_at_post < 0.025) | (y_at_post > 0.135))
    assert blocked.sum() >= 5 and visible.sum() >= 5
    assert np.all(scan.ranges[blocked] < 0.8)
    np.testing.assert_allclose(scan.ranges[visible], expected[visible], atol=1e-3)
    rec.__exit__(None, None, None)


@pytest.mark.parametrize("slope", [0.0, 8.0, 15.0])
def test_robots_rest_on_the_terrain(tmp_path, slope):
    sim, rec = _sim(tmp_path, plane_world(slope_deg=slope))
    for yaw in (0.0, math.pi / 2, 0.7):
        sim.place(0, 1.0, 0.5, yaw, 0.0)
        roll, pitch, got_yaw = rotations.to_rpy(sim.robots[0].T_world_base[:3, :3])
        # The floor rises along +x: facing +x the nose is up (negative pitch in REP-103);
        # facing +y the left side (toward -x) is low (negative roll).
        grade = math.tan(math.radians(slope))
        expected_pitch = -math.atan(grade * math.cos(yaw))
        expected_roll = math.atan(-grade * math.sin(yaw) * math.cos(expected_pitch))
        assert pitch == pytest.approx(expected_pitch, abs=math.radians(0.2))
        assert roll == pytest.approx(expected_roll, abs=math.radians(0.5))
        assert got_yaw == pytest.approx(yaw, abs=1e-9)
        floor_z = 1.0 * math.tan(math.radians(slope))
        assert sim.robots[0].T_world_base[2, 3] == pytest.approx(floor_z, abs=0.01)
    rec.__exit__(None, None, None)


def test_tilt_joint_raises_the_scan_plane():
    T = mounts.T_tilt_laser(math.radians(30))
    forward = T[:3, :3] @ [1.0, 0.0, 0.0]
    assert forward[2] == pytest.approx(0.5) and forward[0] == pytest.approx(math.sqrt(3) / 2)


@pytest.mark.parametrize("material, lo, hi", [("sand", 1.15, 1.70), ("concrete", 1.0, 1.06)])
def test_wheel_odometry_overestimates_with_terrain_slip(tmp_path, material, lo, hi):
    sim, rec = _sim(tmp_path, plane_world(material=material))
    sim.place(0, -5.0, 0.0, 0.0, 0.0)
    ratios = []
    for _ in range(8):
        start_true, start_odom = sim.robots[0].xy.copy(), sim.robots[0].odom.copy()
        sim.drive(0, 1.0, 0.0)
        true = np.linalg.norm(sim.robots[0].xy - start_true)
        odom = np.linalg.norm(sim.robots[0].odom[:2] - start_odom[:2])
        ratios.append(odom / true)
    # Encoders count the commanded track travel; on sand 25 % +- 10 % of it is lost.
    assert lo < np.median(ratios) < hi
    rec.__exit__(None, None, None)


def test_imu_roll_pitch_accurate_and_yaw_drifts(tmp_path):
    sim, rec = _sim(tmp_path, plane_world(slope_deg=10.0))
    sim.place(0, 0.0, 0.0, 0.5, 0.0)
    errors, yaw_err = [], []
    for _ in range(3000):  # 5 minutes at 10 Hz
        sim.tick()
        imu = sim.robots[0].last_imu
        measured = rotations.to_rpy(rotations.from_quaternion(imu.orientation))
        truth = rotations.to_rpy(sim.robots[0].T_world_base[:3, :3])
        errors.append(np.degrees(measured[:2] - truth[:2]))
        yaw_err.append(np.degrees(measured[2] - truth[2]))
    errors = np.array(errors)
    assert np.abs(errors).max() < 3.0  # "accurate to about a degree"
    assert np.sqrt((errors**2).mean()) < 1.5
    # Gravity in the body frame points along the floor normal (10 degree slope).
    accel = sim.robots[0].last_imu.linear_acceleration
    assert math.degrees(math.acos(accel[2] / np.linalg.norm(accel))) == pytest.approx(10.0, abs=1.0)
    # Yaw wanders: its error changes over minutes (no magnetometer fix underground).
    assert abs(yaw_err[-1] - yaw_err[0]) > 0.05
    rec.__exit__(None, None, None)


def test_panel_sway_has_the_configured_spread(tmp_path):
    from platoon_slam.config import MappingConfig, PanelConfig
    from platoon_slam.geometry import se2
    from platoon_slam.platoon.meter import PanelMeter

    sim, rec = _sim(tmp_path, plane_world(), panel=PanelConfig(sway_m=0.02, sway_deg=2.0))
    sim.place(0, 1.6, 0.0, 0.0, 0.0)
    sim.place(1, 0.0, 0.0, 0.0, 0.0)
    meter = PanelMeter(MappingConfig())
    errors = []
    for _ in range(150):  # each scan sees the panel somewhere else
        T = meter.measure(sim.scan(1, 0.0), None)
        true = se2.inverse(se2.from_xytheta(*sim.true_pose2d(1))) @ se2.from_xytheta(*sim.true_pose2d(0))
        errors.append(se2.to_xytheta(se2.inverse(true) @ T))
    errors = np.array(errors)
    # The laser adds ~mm; the spread is the panel's (sampling error of a std at n=150: ~6 %).
    assert errors[:, 0].std() == pytest.approx(0.02, rel=0.25)
    assert np.degrees(errors[:, 2].std()) == pytest.approx(2.0, rel=0.25)
    rec.__exit__(None, None, None)
