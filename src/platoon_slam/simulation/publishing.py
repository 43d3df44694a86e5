"""What each simulated robot publishes every tick, as its real drivers would: IMU, track
encoders, wheel odometry (and its /tf), and its ground-truth pose under /ground_truth/."""

from __future__ import annotations

import math

import numpy as np

from .. import mounts, topics
from ..config import LaserConfig, SimulationConfig
from ..formats.bag_writer import BagRecorder, T, covariance, header, pose_msg, tf_message, transform_msg, vector3
from ..geometry import rotations, se2, se3
from ..types import ImuSample, LaserScan


class StatePublisher:
    def __init__(self, cfg: SimulationConfig, recorder: BagRecorder, dt: float):
        self.cfg, self.rec, self.dt = cfg, recorder, dt
        self._cov = _covariances(cfg)

    def state(self, robot, t: float) -> None:
        """A tick's IMU, wheels, odometry (and its /tf) and ground-truth pose of one robot."""
        name, rot = robot.name, robot.T_world_base[:3, :3]
        omega = rotations.so3_log(robot.prev_rot.T @ rot) / self.dt
        robot.prev_rot = rot
        quat, gyro, accel = robot.imu.measure(t, self.dt, rot, omega)
        robot.last_imu = ImuSample(t, quat, gyro, accel)
        cov = self._cov
        self.rec.write(
            topics.imu(name),
            "sensor_msgs/msg/Imu",
            T["sensor_msgs/msg/Imu"](
                header=header(t, f"{name}/imu_link"),
                orientation=pose_msg((0, 0, 0), quat).orientation,
                orientation_covariance=cov["orientation"],
                angular_velocity=vector3(gyro),
                angular_velocity_covariance=cov["gyro"],
                linear_acceleration=vector3(accel),
                linear_acceleration_covariance=cov["accel"],
            ),
            t,
        )
        self._odometry(robot, t)
        gt_quat = rotations.to_quaternion(rot)
        self.rec.write(
            topics.gt_pose(name),
            "geometry_msgs/msg/PoseStamped",
            T["geometry_msgs/msg/PoseStamped"](
                header=header(t, "world"), pose=pose_msg(robot.T_world_base[:3, 3], gt_quat)
            ),
            t,
        )

    def _odometry(self, robot, t: float) -> None:
        """The driver's dead reckoning from encoder ticks (what a real robot's odom topic holds)."""
        p, name = self.cfg.platform, robot.name
        left, right = robot.encoders.read()
        dl = (left - robot.last_ticks[0]) * p.sprocket_radius
        dr = (right - robot.last_ticks[1]) * p.sprocket_radius
        robot.last_ticks = (left, right)
        ds, dth = 0.5 * (dl + dr), (dr - dl) / p.track_width
        x, y, th = robot.odom
        robot.odom = np.array(
            [x + ds * math.cos(th + dth / 2), y + ds * math.sin(th + dth / 2), float(se2.wrap_angle(th + dth))]
        )
        quat = rotations.to_quaternion(rotations.rot_z(robot.odom[2]))
        self.rec.write(
            topics.wheels(name),
            "sensor_msgs/msg/JointState",
            T["sensor_msgs/msg/JointState"](
                header=header(t, f"{name}/base_link"),
                name=[f"{name}/left_track_joint", f"{name}/right_track_joint"],
                position=np.array([left, right]),
                velocity=np.array([dl, dr]) / p.sprocket_radius / self.dt,
                effort=np.zeros(0),
            ),
            t,
        )
        Twist = T["geometry_msgs/msg/Twist"]
        odom_base = se3.from_xyz_rpy(robot.odom[0], robot.odom[1], 0.0, 0.0, 0.0, robot.odom[2])
        self.rec.write(
            topics.TF,
            "tf2_msgs/msg/TFMessage",
            tf_message([transform_msg(header(t, f"{name}/odom"), f"{name}/base_link", odom_base)]),
            t,
        )
        self.rec.write(
            topics.odom(name),
            "nav_msgs/msg/Odometry",
            T["nav_msgs/msg/Odometry"](
                header=header(t, f"{name}/odom"),
                child_frame_id=f"{name}/base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose_msg((robot.odom[0], robot.odom[1], 0.0), quat), covariance=self._cov["odom_pose"]
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=Twist(linear=vector3((ds / self.dt, 0, 0)), angular=vector3((0, 0, dth / self.dt))),
                    covariance=self._cov["odom_twist"],
                ),
            ),
            t,
        )

    def scan(self, name: str, t: float, scan: LaserScan, lc: LaserConfig) -> None:
        """A scan, the tilt it was taken at (its joint state and /tf, as robot_state_publisher
        would)."""
        self.rec.write(
            topics.tilt(name),
            "sensor_msgs/msg/JointState",
            T["sensor_msgs/msg/JointState"](
                header=header(t, f"{name}/tilt_base"),
                name=[f"{name}/tilt_joint"],
                position=np.array([scan.tilt]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            ),
            t,
        )
        joint = transform_msg(header(t, f"{name}/tilt_base"), f"{name}/laser", mounts.T_tilt_laser(scan.tilt))
        self.rec.write(topics.TF, "tf2_msgs/msg/TFMessage", tf_message([joint]), t)
        self.rec.write(
            topics.scan(name),
            "sensor_msgs/msg/LaserScan",
            T["sensor_msgs/msg/LaserScan"](
                header=header(t, f"{name}/laser"),
                angle_min=scan.angle_min,
                angle_max=scan.angle_min + scan.angle_increment * (lc.beams - 1),
                angle_increment=scan.angle_increment,
                time_increment=lc.scan_time / 1024.0,
                scan_time=lc.scan_time,
                range_min=lc.range_min,
                range_max=lc.range_max,
                ranges=scan.ranges.astype(np.float32),
                intensities=np.zeros(0, np.float32),
            ),
            t,
        )


def _covariances(cfg: SimulationConfig) -> dict[str, np.ndarray]:
    """Row-major covariance arrays the messages carry (fixed for a run)."""
    ic = cfg.imu
    rp_var = math.radians(math.hypot(ic.roll_pitch_bias_deg, ic.roll_pitch_noise_deg)) ** 2
    return {
        "orientation": covariance([rp_var, rp_var, math.radians(10.0) ** 2]),
        "gyro": covariance([math.radians(ic.gyro_noise_dps) ** 2] * 3),
        "accel": covariance([ic.accel_noise**2] * 3),
        "odom_pose": covariance([0.05, 0.05, 1e6, 1e6, 1e6, 0.1]),
        "odom_twist": covariance([0.01, 1e6, 1e6, 1e6, 1e6, 0.01]),
    }
