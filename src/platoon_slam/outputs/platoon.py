"""The platoon mode's map folder: everything `platoon-slam map` writes for a platoon recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__, topics
from .. import config as cfgmod
from ..geometry import rotations, se3
from ..mapper.methods import method_of
from ..formats import atomic, manifest, pointcloud, tum
from ..formats.bag_writer import BagRecorder, T, header_ns, pose_msg, tf_message, transform_msg
from ..modes.result import PLATOON


def write_outputs(result, out_dir: Path | str, overwrite: bool = False, source: str = "") -> dict[str, Path]:
    """Trajectories (TUM + PoseStamped MCAP), map (PLY, PCD), the graph (g2o), resolved config,
    summary, and the folder's manifest; another run's outputs in ``out_dir`` are refused, or
    replaced with ``overwrite`` (formats/manifest.py). ``source``: the recording mapped."""
    out_dir = Path(out_dir)
    manifest.prepare(out_dir, overwrite)
    cfg = result.config
    paths = {}
    trajectories = {robot: result.trajectory(robot) for robot in result.robots}
    for robot, (stamps, poses) in trajectories.items():
        paths[f"{robot}_tum"] = out_dir / f"{robot}.tum"
        tum.write(paths[f"{robot}_tum"], stamps, poses)
    paths["poses_mcap"] = out_dir / "poses.mcap"
    with BagRecorder(paths["poses_mcap"], epoch=0.0) as rec:  # stamps are the recording's own
        for robot, (stamps, poses) in trajectories.items():
            for ns, pose in zip(stamps, poses):
                q = rotations.to_quaternion(pose[:3, :3])
                msg = T["geometry_msgs/msg/PoseStamped"](header=header_ns(ns, "map"), pose=pose_msg(pose[:3, 3], q))
                rec.write_at(f"/platoon_slam/{robot}/pose", "geometry_msgs/msg/PoseStamped", msg, ns)
        for ns, transform in map_transforms(result):
            rec.write_at(topics.TF, "tf2_msgs/msg/TFMessage", tf_message([transform]), ns)
    paths["map_ply"], paths["map_pcd"] = out_dir / "map.ply", out_dir / "map.pcd"
    pointcloud.write_ply(paths["map_ply"], result.cloud)
    pointcloud.write_pcd(paths["map_pcd"], result.cloud)
    from . import figures

    paths["map_png"] = figures.map_top(
        out_dir / "map_top",
        result.cloud,
        {r: p[:, :3, 3] for r, (_, p) in trajectories.items()},
        f"map ({cfg.method}), from above",
    )
    paths["map_svg"] = paths["map_png"].with_suffix(".svg")
    if result.pose_graph is not None:  # the graph method's solved pose graph, for g2o's own tools
        from ..datasets import g2o

        paths["graph_g2o"] = g2o.write(out_dir / "graph.g2o", result.pose_graph, result.pose_graph.poses)
    paths["config"] = out_dir / "config.yaml"
    atomic.write_text(paths["config"], cfgmod.dump(cfg))
    paths["summary"] = out_dir / "summary.json"
    atomic.write_text(paths["summary"], json.dumps(summary(result), indent=2) + "\n")
    paths["manifest"] = manifest.start(out_dir, paths, PLATOON, source)
    return paths


def map_transforms(result):
    """(stamp in ns, TransformStamped) of each robot at each cycle: map -> its odometry frame,
    the correction REP-105 puts above the odometry (``T_map_base T_odom_base^-1``), so that the
    recording's own /tf (odom -> base_link -> laser) places its scans in the map; map ->
    base_link for a robot whose odometry is not in every cycle (a frame has one parent)."""
    for robot in result.robots:
        stamps, poses = result.trajectory(robot)
        frames = result.odometry_frames.get(robot)
        cycles = [c for c in result.cycles if robot not in c.faults.robots_lost]  # its trajectory's
        with_odometry = frames is not None and all(robot in c.measured.odometry for c in cycles)
        for ns, pose, cycle in zip(stamps, poses, cycles):
            if with_odometry:
                T_map_odom = pose @ se3.inverse(cycle.measured.odometry[robot])
                yield ns, transform_msg(header_ns(ns, "map"), frames[0], T_map_odom)
            else:
                yield ns, transform_msg(header_ns(ns, "map"), f"{robot}/base_link", pose)


def _count_skipped(cycles) -> dict[str, int]:
    counts: dict[str, int] = {}
    for c in cycles:
        for reason, n in c.faults.skipped_scans.items():
            counts[reason] = counts.get(reason, 0) + n
    return counts


def faults_noticed(result) -> dict[str, list]:
    """What the mapper noticed, from consistency between the measurements, by cycle number."""
    cycles = result.cycles
    by_cycle = {
        "panel_missed": [  # where the follower was there to see it
            c.index
            for t, c in enumerate(cycles)
            if (not c.measured.panel_2 or (t and not c.measured.panel_1))
            and result.config.follower not in c.faults.robots_lost
        ],
        "panel_refused": [c.index for c in cycles if c.faults.panels_refused],
        "panel_scan_stale": [c.index for c in cycles if c.faults.stale_scans],
        "garbage_sweep": [c.index for c in cycles if c.faults.garbage_returns],
        "sweep_scans_skipped": [c.index for c in cycles if c.faults.skipped_scans],
        "imu_stuck": [c.index for c in cycles if c.faults.imu_stuck],
        "imu_jumped": [c.index for c in cycles if c.faults.imu_jumped],
        "wheel_slip": [c.index for c in cycles if c.faults.wheel_slip or c.faults.reg3d_reseeded],
        "registration_refused": [
            c.index
            for c in cycles[1:]
            if (c.measured.reg3d is not None and not c.measured.reg3d_used)
            or (c.measured.icp is not None and not c.measured.icp_used)
        ],
        "loop_closure_refused": [cycles[lc.later].index for lc in result.loop_closures if not lc.accepted],
    }
    return {kind: found for kind, found in by_cycle.items() if found}


def summary(result) -> dict:
    cycles = result.cycles
    seconds = np.array([c.seconds for c in cycles])
    tenth = max(10, len(cycles) // 10)  # time per cycle at the start and the end of the run
    lead = result.trajectory(result.config.lead)[1]
    return {
        "mode": PLATOON,
        "version": __version__,
        "method": result.config.method,
        "cycles": len(cycles),
        "stopped": result.stopped,
        "recording_cut_short": None if result.recovered is None else result.recovered.as_dict(),
        "panel_found_step1": int(sum(c.measured.panel_1 for c in cycles[1:])),
        "panel_found_step2": int(sum(c.measured.panel_2 for c in cycles)),
        "panel_refused_by_gyro": int(sum(c.faults.panels_refused for c in cycles)),
        "sweep_scans_skipped": _count_skipped(cycles),
        # Where a robot moved by dead reckoning for want of a panel (missed, or refused).
        "cycles_without_step1_panel": [c.index for c in cycles[1:] if c.measured.T_F_L_1 is None],
        "cycles_without_step2_panel": [c.index for c in cycles if c.measured.T_F_L_2 is None],
        "faults_noticed": faults_noticed(result),
        "dof": method_of(result.config).dof,
        "icp_used": int(sum(c.measured.icp_used for c in cycles)),  # 2D slice ICP
        "registration3d_used": int(sum(c.measured.reg3d_used for c in cycles)),  # 6-DoF graph
        "map_points": int(len(result.cloud)),
        "loop_closures": [
            {"earlier": lc.earlier, "later": lc.later, "accepted": lc.accepted, "reason": lc.reason}
            for lc in result.loop_closures
        ],
        "end_position_covariance_m2": (
            None if result.end_position_covariance is None else result.end_position_covariance.tolist()
        ),
        "lead_path_m": float(np.linalg.norm(np.diff(lead[:, :3, 3], axis=0), axis=1).sum()) if len(lead) > 1 else 0.0,
        "seconds_total": result.seconds,
        "seconds_by_stage": result.stage_seconds,
        "seconds_per_cycle_median": float(np.median(seconds)),
        "seconds_per_cycle_first_tenth": float(np.median(seconds[:tenth])),
        "seconds_per_cycle_last_tenth": float(np.median(seconds[-tenth:])),
        **_behind_summary(result),
    }


def _found(cycle, robot: str, step: str) -> bool:
    m = cycle.measured.behind.get(robot)
    return m is not None and getattr(m, step) is not None


def _behind_summary(result) -> dict:
    """A longer platoon's robots and the panels each follower behind the first found, and the
    followers lost, from which cycle (a pair that lost none has none of these)."""
    cycles, out = result.cycles, {}
    if result.behind:
        out["robots"] = result.robots
        out["followers_behind"] = {
            name: {
                "panel_found_step1": int(sum(_found(c, name, "T_1") for c in cycles[1:])),
                "panel_found_step2": int(sum(_found(c, name, "T_2") for c in cycles)),
            }
            for name in result.behind
        }
    lost: dict[str, int] = {}  # robot -> the first cycle it took no part in
    for c in cycles:
        for robot in c.faults.robots_lost:
            lost.setdefault(robot, c.index)
    return {**out, "robots_lost": lost} if lost else out


def write_mesh_outputs(map_dir: Path | str, wall_height: float = 2.0, voxel: float = 0.08) -> dict[str, Path]:
    """The mapped space's mesh (PLY, OBJ, STL) and its cross-section profile along the path
    (CSV, PNG, SVG) beside the map, in any map folder (outputs/map_folder.py). A 2D map has no
    heights: its free space is raised to walls ``wall_height`` high, and its profile gives
    widths alone."""
    import trimesh

    from ..mapping.mesh import cross_sections, extruded_mesh, tube_mesh
    from .map_folder import read

    folder = read(map_dir)
    map_dir = folder.path
    if folder.flat:
        vertices, faces = extruded_mesh(folder.cloud, folder.sensors, wall_height, voxel)
    else:
        robots = folder.floor if folder.body is not None else np.zeros((0, 3))  # a bare scanner has no body
        vertices, faces = tube_mesh(folder.cloud, folder.sensors, robots, folder.body or (0.0, 0.0), voxel)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    paths = {}
    for ext in ("ply", "obj", "stl"):
        paths[f"mesh_{ext}"] = map_dir / f"mesh.{ext}"
        with atomic.replacing(paths[f"mesh_{ext}"]) as tmp:
            mesh.export(tmp)
    path = folder.trajectories[folder.scanner][1][:, :3, 3]
    profile = cross_sections(vertices, faces, path + [0.0, 0.0, 0.5])  # inside, above the floor
    if folder.flat:
        profile[:, 2] = np.nan  # the walls' height is the one given, not measured
    paths["sections_csv"] = map_dir / "cross_sections.csv"
    with atomic.replacing(paths["sections_csv"]) as tmp:
        np.savetxt(tmp, profile, delimiter=",", fmt="%.3f", header="distance_m,width_m,height_m", comments="")
    from . import figures

    figures.style()
    paths["sections_png"] = figures.cross_section_figure(profile, map_dir / "cross_sections")
    paths["sections_svg"] = paths["sections_png"].with_suffix(".svg")
    manifest.add(map_dir, paths, "mesh")
    return paths
