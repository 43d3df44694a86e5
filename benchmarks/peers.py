"""The tools a user would otherwise pick, run on the same recordings as our methods.

Both get the lead's stop-and-go 3D sweeps (assembled from the tilt scans exactly as our
mapper does, in the lead's base frame, its own body cropped) and nothing else: no panel, no
IMU, no odometry. How they are run, and why that is fair:

- KISS-ICP (kiss-icp on PyPI, Vizzo et al. 2023): scan-to-map ICP with its own constant-velocity
  prediction. Each sweep is one frame; the lead is still while it sweeps, so de-skewing is off.
  max_range is the laser's 4 m, voxel size 0.1 m (its default, max_range / 100, would be 4 cm,
  finer than the sweep's scan lines); everything else is KISS-ICP's default.
- small_gicp (Koide 2024) GICP scan to scan, seeded with the previous step (constant velocity,
  as a user without odometry would), downsampling 0.1 m, correspondences up to 1 m.

The robots move 0.85-0.95 m between sweeps, which is a large step for both (they are built for
10-20 Hz lidar), but a constant-velocity guess is close since the steps are nearly equal.
"""

from __future__ import annotations

import time

import numpy as np

from platoon_slam import mounts
from platoon_slam.config import MappingConfig
from platoon_slam.datasets import Recording
from platoon_slam.datasets.cycles import read_cycles
from platoon_slam.sensors import tilt_scan


def lead_sweeps(bag, cfg: MappingConfig = MappingConfig()) -> tuple[np.ndarray, list[np.ndarray]]:
    """(stamps, sweeps in the lead's base frame with its own body cropped)."""
    T_base_tilt = mounts.T_base_tilt(cfg.platform)
    body = mounts.body_half_extents(cfg.platform, cfg.self_filter_margin)
    stamps, sweeps = [], []
    with Recording(bag) as rec:
        for cycle in read_cycles(rec, cfg.lead, cfg.follower):
            if not cycle.sweep:
                continue
            points = tilt_scan.sweep_to_base(cycle.sweep, T_base_tilt)
            sweeps.append(tilt_scan.crop_box(points, np.eye(4), body))
            stamps.append(cycle.stamp)
    return np.array(stamps), sweeps


def kiss_icp(sweeps: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """Poses (N,4,4) of each sweep in the first one's frame, and seconds per sweep."""
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.data.max_range, config.data.min_range, config.data.deskew = 4.0, 0.1, False
    config.mapping.voxel_size = 0.1
    odometry = KissICP(config)
    poses = []
    started = time.perf_counter()
    for points in sweeps:
        odometry.register_frame(points, np.zeros(len(points)))
        poses.append(odometry.last_pose.copy())
    return np.array(poses), (time.perf_counter() - started) / len(sweeps)


def small_gicp_scan_to_scan(sweeps: list[np.ndarray]) -> tuple[np.ndarray, float]:
    import small_gicp

    poses, step = [np.eye(4)], np.eye(4)
    started = time.perf_counter()
    prepared = [small_gicp.preprocess_points(points, 0.1) for points in sweeps[:1]]
    for points in sweeps[1:]:
        prepared.append(small_gicp.preprocess_points(points, 0.1))
        (target, tree), (source, _) = prepared[-2], prepared[-1]
        result = small_gicp.align(target, source, tree, init_T_target_source=step, max_correspondence_distance=1.0)
        step = np.asarray(result.T_target_source)
        poses.append(poses[-1] @ step)
        prepared.pop(0)
    return np.array(poses), (time.perf_counter() - started) / len(sweeps)


PEERS = {"KISS-ICP": kiss_icp, "small_gicp GICP": small_gicp_scan_to_scan}
