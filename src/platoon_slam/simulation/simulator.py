"""The simulated platoon: true robot states on the terrain, a shared clock, and the sensor
messages each robot publishes, written to the recording as real robots would write them.

Time advances in ticks of 1/imu.rate seconds. In every tick each robot publishes its IMU,
encoder, odometry and ground-truth messages whether it moves or not; a moving robot's pose
advances by one tick of its commanded motion, degraded by the slip of the floor under it.
"""

from __future__ import annotations

import json
import math
from typing import Any, cast

import numpy as np

from .. import mounts, topics
from ..config import Material, SimulationConfig
from ..geometry import se2, se3
from ..formats.bag_writer import BagRecorder, T, header, pose_msg, tf_message, transform_msg
from ..platoon.procedure import Phase
from ..types import EncoderReading, ImuSample, LaserScan
from . import bodies
from .publishing import StatePublisher
from .raycast import RayCaster
from .sensors import Encoders, ImuModel, LaserModel, ServoModel, TrackSlip
from .worlds import World


class RobotState:
    def __init__(self, name: str, cfg: SimulationConfig, rng_seeds, carries_panel: bool):
        rngs = [np.random.default_rng(s) for s in rng_seeds]
        self.name = name
        self.carries_panel = carries_panel
        self.laser = LaserModel(cfg.laser, rngs[0])
        self.servo = ServoModel(cfg.servo, rngs[1])
        self.imu = ImuModel(cfg.imu, rngs[2])
        self.slip_rng = rngs[3]
        self.encoders = Encoders(cfg.platform)
        self.xy = np.zeros(2)
        self.yaw = 0.0
        self.T_world_base = np.eye(4)
        self.prev_rot = np.eye(3)
        self.odom = np.zeros(3)  # x, y, theta integrated from encoder ticks by the driver
        self.last_ticks = (0.0, 0.0)
        self.last_imu: ImuSample | None = None
        self.tilt_reported = 0.0
        self.panel_offset = np.eye(4)  # the swaying panel's offset from its nominal mount


class PlatoonSimulator:
    def __init__(self, cfg: SimulationConfig, world: World, recorder: BagRecorder, seed_sequence):
        self.cfg = cfg
        self.world = world
        self.rec = recorder
        self.dt = 1.0 / cfg.imu.rate
        self.t = 0.0
        names = topics.robot_names(cfg.platoon.robots)
        seeds = seed_sequence.spawn(len(names))
        self.robots = [
            RobotState(name, cfg, seeds[i].spawn(4), carries_panel=i < len(names) - 1) for i, name in enumerate(names)
        ]
        self._body = bodies.body_mesh(cfg.platform)
        self._head = bodies.laser_head_mesh(cfg.platform)
        self._panel = bodies.panel_mesh(cfg.panel)
        self._dynamic: tuple[int, list[RayCaster]] | None = None
        self.publisher = StatePublisher(cfg, recorder, self.dt)
        self._motion_version = 0
        self.platoon_log: list[dict] = []

    # ------------------------------------------------------------------ placement and truth

    def place(self, index: int, x: float, y: float, yaw: float, z_hint: float) -> None:
        robot = self.robots[index]
        robot.xy = np.array([x, y], float)
        robot.yaw = float(yaw)
        robot.T_world_base = self._settle(robot.xy, robot.yaw, z_hint)
        robot.prev_rot = robot.T_world_base[:3, :3]
        self._motion_version += 1

    def true_pose2d(self, index: int) -> np.ndarray:
        r = self.robots[index]
        return np.array([r.xy[0], r.xy[1], r.yaw])

    def _settle(self, xy: np.ndarray, yaw: float, z_hint: float) -> np.ndarray:
        """Rest the robot on the floor: highest contact under each quarter of each track."""
        p = self.cfg.platform
        xs = np.linspace(-p.length / 2, p.length / 2, 8)
        c, s = math.cos(yaw), math.sin(yaw)
        local = np.array([(x, side * p.track_width / 2) for side in (1, -1) for x in xs])
        world_xy = xy + local @ np.array([[c, -s], [s, c]]).T
        z = self.world.floor_heights(world_xy, z_hint + 0.35)
        z = np.where(np.isfinite(z), z, z_hint)
        # The track rests on the highest contact in each quarter (left/right x rear/front).
        quarter = np.arange(len(z)) // (len(xs) // 2)
        support = np.array([np.flatnonzero(quarter == q)[np.argmax(z[quarter == q])] for q in range(4)])
        A = np.column_stack([np.ones(4), local[support]])
        a, b, cy = np.linalg.lstsq(A, z[support], rcond=None)[0]
        pitch = -math.atan(b)  # REP-103: positive pitch puts the nose down
        roll = math.atan(cy * math.cos(pitch))
        return se3.from_xyz_rpy(xy[0], xy[1], a, roll, pitch, yaw)

    # ------------------------------------------------------------------ clock and publishing

    def tick(self) -> None:
        self.t += self.dt
        for robot in self.robots:
            self.publisher.state(robot, self.t)

    def wait(self, duration: float) -> None:
        for _ in range(max(1, math.ceil(duration / self.dt - 1e-9))):
            self.tick()

    # ------------------------------------------------------------------ actions

    def drive(self, index: int, distance: float, angle: float) -> None:
        """Execute one command: turn in place by ``angle`` or drive ``distance``, in ticks."""
        p = self.cfg.platform
        robot = self.robots[index]
        duration = abs(distance) / p.speed + abs(angle) / p.turn_rate
        n = max(1, math.ceil(duration / self.dt - 1e-9))
        slips: dict[str, TrackSlip] = {}
        dc, da = distance / n, angle / n
        for _ in range(n):
            material = self.world.material_at(*robot.xy)
            if material not in slips:
                slips[material] = TrackSlip(self.cfg.slip[cast(Material, material)], robot.slip_rng)
            slip = slips[material]
            robot.encoders.drive(dc - da * p.track_width / 2, dc + da * p.track_width / 2)
            forward = dc * (1.0 - slip.forward)
            dyaw = da * (1.0 - slip.turn) + dc * slip.yaw_per_m
            mid = robot.yaw + dyaw / 2
            robot.xy = robot.xy + forward * np.array([math.cos(mid), math.sin(mid)])
            robot.yaw = float(se2.wrap_angle(robot.yaw + dyaw))
            robot.T_world_base = self._settle(robot.xy, robot.yaw, robot.T_world_base[2, 3])
            self._motion_version += 1
            self.tick()

    def sway_panel(self, robot: RobotState) -> None:
        """Draw where the swaying panel is at the moment of a scan."""
        pc = self.cfg.panel
        if robot.carries_panel and (pc.sway_m > 0 or pc.sway_deg > 0):
            dx, dy = pc.sway_m * robot.slip_rng.standard_normal(2)
            dyaw = math.radians(pc.sway_deg) * robot.slip_rng.standard_normal()
            robot.panel_offset = se3.from_xyz_rpy(dx, dy, 0.0, 0.0, 0.0, dyaw)
            self._motion_version += 1  # the scene changed: rebuild the robots' meshes

    def _casters(self) -> list[RayCaster]:
        """The world plus every robot's body and panel at its current pose."""
        if self._dynamic is None or self._dynamic[0] != self._motion_version:
            meshes = []
            for robot in self.robots:
                meshes += [part.copy().apply_transform(robot.T_world_base) for part in (self._body, self._head)]
                if robot.carries_panel:
                    meshes.append(self._panel_in_world(robot))
            self._dynamic = (self._motion_version, [self.world.caster, RayCaster(meshes)])
        return self._dynamic[1]

    def _panel_in_world(self, robot: RobotState):
        """The panel mesh where it really is: nominal mount, then its sway offset."""
        T_base_panel = mounts.T_base_panel(self.cfg.panel)
        T = robot.T_world_base @ T_base_panel @ robot.panel_offset @ se3.inverse(T_base_panel)
        return self._panel.copy().apply_transform(T)

    def laser_pose(self, robot: RobotState) -> np.ndarray:
        return robot.T_world_base @ mounts.T_base_tilt(self.cfg.platform) @ mounts.T_tilt_laser(robot.servo.angle)

    def scan(self, index: int, tilt: float, panel: bool = True) -> LaserScan:
        """Robot ``index``'s scan at ``tilt``; a follower's ``panel`` scan (of the robot ahead)
        sways that one's panel and logs their geometry."""
        robot = self.robots[index]
        travel, reported = robot.servo.move_to(tilt)
        if travel > 0.0 and abs(reported - robot.tilt_reported) > 1e-9:
            self.wait(travel)
        robot.tilt_reported = reported
        if index > 0 and panel:
            self.sway_panel(self.robots[index - 1])
        T_world_laser = self.laser_pose(robot)
        centre, cos_inc, edge_a, edge_b = robot.laser.true_ranges(self._casters(), T_world_laser)
        ranges = robot.laser.measure(centre, cos_inc, edge_a, edge_b)
        lc = self.cfg.laser
        t, name = self.t, robot.name
        scan = LaserScan(
            t,
            f"{name}/laser",
            robot.laser.angle_min,
            robot.laser.increment,
            lc.range_min,
            lc.range_max,
            ranges,
            reported,
        )
        self.publisher.scan(name, t, scan, lc)
        if index > 0 and panel:
            self._log_platoon_geometry(index, centre, T_world_laser)
        self.wait(lc.scan_time)
        return scan

    def _log_platoon_geometry(self, index: int, centre_ranges, T_world_laser) -> None:
        """Ground truth of a panel scan: separation, angles, and beams that hit the panel."""
        ahead, me = self.robots[index - 1], self.robots[index]
        panel = RayCaster(self._panel_in_world(ahead))
        angles = me.laser.angles
        dirs = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)]) @ T_world_laser[:3, :3].T
        d_panel = panel.distances(np.broadcast_to(T_world_laser[:3, 3], dirs.shape), dirs, 10.0)
        on_panel = np.isfinite(d_panel) & np.isclose(d_panel, centre_ranges, rtol=0.0, atol=1e-4)
        rel = se2.inverse(se2.from_xytheta(*self.true_pose2d(index))) @ se2.from_xytheta(*self.true_pose2d(index - 1))
        dx, dy, dth = se2.to_xytheta(rel)
        pc = self.cfg.platoon
        entry: dict[str, Any] = {
            "t": round(self.t, 3),
            "observer": me.name,
            "target": ahead.name,
            "separation_m": round(float(math.hypot(dx, dy)), 4),
            "bearing_deg": round(math.degrees(math.atan2(dy, dx)), 3),
            "heading_difference_deg": round(math.degrees(dth), 3),
            "panel_beams": int(on_panel.sum()),
        }
        entry["within_limits"] = bool(
            entry["separation_m"] < pc.max_separation
            and abs(entry["bearing_deg"]) < pc.max_relative_angle_deg
            and abs(entry["heading_difference_deg"]) < pc.max_relative_angle_deg
        )
        self.platoon_log.append(entry)
        self.rec.write(
            topics.GT_PLATOON, "std_msgs/msg/String", T["std_msgs/msg/String"](data=json.dumps(entry)), self.t
        )

    # ------------------------------------------------------------------ recording extras

    def phase(self, cycle: int, phase: Phase, robot: str, event: str) -> None:
        data = json.dumps({"cycle": cycle, "phase": phase.value, "robot": robot, "event": event})
        self.rec.write(topics.PHASE, "std_msgs/msg/String", T["std_msgs/msg/String"](data=data), self.t)

    def publish_static(self) -> None:
        """tf_static mounts and, under /ground_truth/, the world's description and centreline."""
        p = self.cfg.platform
        transforms = []
        for robot in self.robots:
            frames = [("tilt_base", mounts.T_base_tilt(p)), ("imu_link", mounts.T_base_imu(p))]
            if robot.carries_panel:
                frames.append(("panel", mounts.T_base_panel(self.cfg.panel)))
            transforms += [
                transform_msg(header(0.0, f"{robot.name}/base_link"), f"{robot.name}/{child}", pose)
                for child, pose in frames
            ]
        self.rec.write(topics.TF_STATIC, "tf2_msgs/msg/TFMessage", tf_message(transforms), 0.0, latched=True)
        world = {
            "name": self.world.name,
            "spec": self.world.spec,
            "length_m": self.world.length,
            "closed": self.world.closed,
            **self.world.facts,
        }
        self.rec.write(topics.GT_WORLD, "std_msgs/msg/String", T["std_msgs/msg/String"](data=json.dumps(world)), 0.0)
        poses = [
            T["geometry_msgs/msg/PoseStamped"](header=header(0.0, "world"), pose=pose_msg(pt, (0, 0, 0, 1)))
            for pt in self.world.centreline[::4]
        ]
        self.rec.write(
            topics.GT_CENTRELINE,
            "nav_msgs/msg/Path",
            T["nav_msgs/msg/Path"](header=header(0.0, "world"), poses=poses),
            0.0,
        )


class SimRobot:
    """The ``Robot`` interface over one simulated robot."""

    def __init__(self, sim: PlatoonSimulator, index: int):
        self.sim = sim
        self.index = index
        self.name = sim.robots[index].name

    def move(self, distance: float) -> None:
        if abs(distance) > 1e-9:
            self.sim.drive(self.index, distance, 0.0)

    def turn(self, angle: float) -> None:
        if abs(angle) > 1e-9:
            self.sim.drive(self.index, 0.0, angle)

    def scan(self, tilt: float) -> LaserScan:
        return self.sim.scan(self.index, tilt)

    def sweep(self, tilts) -> list[LaserScan]:
        return [self.sim.scan(self.index, tilt, panel=False) for tilt in tilts]

    def read_imu(self) -> ImuSample | None:
        return self.sim.robots[self.index].last_imu

    def read_encoders(self) -> EncoderReading:
        left, right = self.sim.robots[self.index].encoders.read()
        return EncoderReading(self.sim.t, left, right)
