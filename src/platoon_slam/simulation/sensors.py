"""Sensor models: the tilting Hokuyo, its servo, the 9-DoF IMU and track encoders with slip.

Each model takes the true state from the simulator and returns what the real sensor reports.
"""

from __future__ import annotations

import numpy as np

from ..config import ImuConfig, LaserConfig, PlatformConfig, ServoConfig, SlipConfig
from ..geometry import rotations
from .raycast import cast_all

GRAVITY = 9.80665


class LaserModel:
    """URG-04LX class range finder: noise, quantisation, dropouts, grazing loss, mixed pixels."""

    def __init__(self, cfg: LaserConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.increment = np.radians(cfg.angle_increment_deg)
        self.angle_min = -0.5 * (cfg.beams - 1) * self.increment
        self.angles = self.angle_min + self.increment * np.arange(cfg.beams)

    def sigma(self, true_range: np.ndarray) -> np.ndarray:
        c = self.cfg
        if c.noise == "none":
            return np.zeros_like(true_range)
        if c.noise == "percent":
            return 0.01 * c.noise_percent * true_range
        if c.noise == "datasheet":
            return np.where(true_range < 1.0, 0.01, 0.01 * true_range)
        return 0.001 + 0.0012 * true_range

    def true_ranges(self, casters, T_world_laser: np.ndarray):
        """Exact ranges of the centre beams and of the two footprint edges (for mixed pixels)."""
        rot, origin = T_world_laser[:3, :3], T_world_laser[:3, 3]
        half = np.radians(self.cfg.beam_footprint_deg)
        angles = np.concatenate([self.angles, self.angles - half, self.angles + half])
        dirs = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)]) @ rot.T
        origins = np.broadcast_to(origin, dirs.shape)
        dist, cos_inc = cast_all(casters, origins, dirs, max_range=self.cfg.range_max * 1.5)
        n = self.cfg.beams
        return dist[:n], cos_inc[:n], dist[n : 2 * n], dist[2 * n :]

    def measure(self, centre, cos_inc, edge_a, edge_b) -> np.ndarray:
        c, rng = self.cfg, self.rng
        r = centre.copy()
        # Mixed pixels: the footprint straddles a depth edge, the return lies between surfaces.
        near = np.minimum(edge_a, edge_b)
        far = np.maximum(edge_a, edge_b)
        with np.errstate(invalid="ignore"):  # inf - inf where both footprint edges miss
            edge = np.isfinite(far) & (far - near > c.mixed_pixel_edge)
        draw = rng.random(len(r))
        mix = edge & (draw < c.mixed_pixel_probability)
        lost = edge & ~mix & (draw < c.mixed_pixel_probability + c.edge_dropout_probability)
        w = rng.random(len(r))
        r[mix] = (w * near + (1 - w) * far)[mix]
        finite = np.isfinite(r)
        r[finite] += self.sigma(r[finite]) * rng.standard_normal(finite.sum())
        if c.range_resolution > 0:
            r[finite] = np.round(r[finite] / c.range_resolution) * c.range_resolution
        grazing = cos_inc < np.cos(np.radians(c.max_incidence_deg))
        dropout = rng.random(len(r)) < c.dropout_probability
        r[(grazing & ~mix) | dropout | lost | (r > c.range_max)] = np.inf
        r[r < c.range_min] = -np.inf
        return r


class ServoModel:
    """Tilt servo: the true angle scatters about the command; the report is quantised."""

    def __init__(self, cfg: ServoConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.angle = 0.0  # true tilt (rad)

    def sweep(self) -> np.ndarray:
        c = self.cfg
        n = int(np.floor((c.sweep_max_deg - c.sweep_min_deg) / c.step_deg + 1e-9)) + 1
        return np.radians(c.sweep_min_deg + c.step_deg * np.arange(n))

    def move_to(self, command: float) -> tuple[float, float]:
        """Return (travel time, reported angle) after commanding ``command`` radians."""
        c = self.cfg
        travel = abs(command - self.angle) / np.radians(c.speed_dps) + c.settle_time
        self.angle = command + np.radians(c.backlash_deg) * self.rng.standard_normal()
        step = np.radians(c.resolution_deg)
        return travel, float(np.round(self.angle / step) * step)


class ImuModel:
    """Roll/pitch with a per-run bias plus noise; yaw drifting at a constant rate plus a random
    walk (a magnetometer is useless in basalt); gyro with bias; gravity-aligned accelerometer."""

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.rp_bias = np.radians(cfg.roll_pitch_bias_deg) * rng.standard_normal(2)
        self.yaw_rate = np.radians(cfg.yaw_drift_deg_per_min) / 60.0 * rng.standard_normal()
        self.gyro_bias = np.radians(cfg.gyro_bias_dps) * rng.standard_normal(3)
        self.yaw_walk = 0.0

    def measure(self, t: float, dt: float, rot_world_base: np.ndarray, omega_body: np.ndarray):
        c, rng = self.cfg, self.rng
        self.yaw_walk += np.radians(c.yaw_random_walk_deg) * np.sqrt(dt) * rng.standard_normal()
        roll, pitch, yaw = rotations.to_rpy(rot_world_base)
        noise = np.radians(c.roll_pitch_noise_deg) * rng.standard_normal(2)
        roll, pitch = np.array([roll, pitch]) + self.rp_bias + noise
        yaw = yaw + self.yaw_rate * t + self.yaw_walk
        quat = rotations.to_quaternion(rotations.from_rpy(roll, pitch, yaw))
        gyro = omega_body + self.gyro_bias + np.radians(c.gyro_noise_dps) * rng.standard_normal(3)
        accel = rot_world_base.T @ np.array([0.0, 0.0, GRAVITY]) + c.accel_noise * rng.standard_normal(3)
        return quat, gyro, accel


class TrackSlip:
    """Slip of one motion command on one material: drawn once (biased, random), then applied
    to each small step of the motion."""

    def __init__(self, cfg: SlipConfig, rng: np.random.Generator):
        self.forward = float(np.clip(cfg.slip_mean + cfg.slip_sigma * rng.standard_normal(), 0.0, 0.9))
        self.yaw_per_m = np.radians(cfg.yaw_bias_deg_per_m + cfg.yaw_sigma_deg_per_m * rng.standard_normal())
        self.turn = float(np.clip(cfg.turn_slip_mean + cfg.turn_slip_sigma * rng.standard_normal(), 0.0, 0.9))


class Encoders:
    """Quantised sprocket angles of the two tracks, as the robot's driver counts them."""

    def __init__(self, cfg: PlatformConfig):
        self.cfg = cfg
        self.left = 0.0  # true sprocket angles (rad)
        self.right = 0.0
        self.tick = 2 * np.pi / cfg.encoder_ticks_per_rev

    def drive(self, d_left: float, d_right: float) -> None:
        self.left += d_left / self.cfg.sprocket_radius
        self.right += d_right / self.cfg.sprocket_radius

    def read(self) -> tuple[float, float]:
        q = self.tick
        return float(np.floor(self.left / q) * q), float(np.floor(self.right / q) * q)
