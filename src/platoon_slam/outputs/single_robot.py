"""The single-robot 2D mode's map folder: trajectory, reference poses, map, summary, manifest."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from . import figures
from ..formats import atomic, manifest, pointcloud, tum
from ..geometry import se2
from ..mapping import scan_consistency
from ..modes.single_robot import ScanLog, ScanMap
from ..modes.result import SINGLE_ROBOT


def write_outputs(result: ScanMap, scan_log: ScanLog, out, robot: str = "robot", overwrite: bool = False) -> dict:
    """The trajectory (TUM, the log's own stamps), the log's reference poses if it has them,
    the map (PLY, PCD, a top-view PNG), summary.json and the manifest; another run's outputs
    in ``out`` are refused, or replaced with ``overwrite``."""
    out = Path(out)
    manifest.prepare(out, overwrite)
    paths = {
        "trajectory": out / f"{robot}.tum",
        "map_ply": out / "map.ply",
        "map_pcd": out / "map.pcd",
        "map_png": out / "map_top.png",
        "summary": out / "summary.json",
    }
    tum.write(paths["trajectory"], result.stamps, result.poses)
    if scan_log.reference is not None:
        paths["reference"] = out / "reference.tum"
        tum.write(paths["reference"], result.stamps, np.array([se2.from_xytheta(*p) for p in scan_log.reference]))
    pointcloud.write_ply(paths["map_ply"], result.cloud)
    pointcloud.write_pcd(paths["map_pcd"], result.cloud)
    path_xyz = np.column_stack([result.poses[:, :2, 2], np.zeros(len(result.poses))])
    figures.map_top(out / "map_top", result.cloud, {robot: path_xyz}, f"map of {Path(scan_log.path).name}, from above")
    paths["map_svg"] = out / "map_top.svg"
    atomic.write_text(paths["summary"], json.dumps(summary(result, scan_log), indent=2) + "\n")
    paths["manifest"] = manifest.start(out, paths, SINGLE_ROBOT, scan_log.path)
    return paths


def summary(result: ScanMap, scan_log: ScanLog) -> dict:
    steps = np.linalg.norm(np.diff(result.poses[:, :2, 2], axis=0), axis=1)
    return {
        "mode": SINGLE_ROBOT,
        "version": __version__,
        "log": scan_log.path,
        "format": scan_log.kind,
        "scans": len(result.poses),
        "with_odometry": int(sum(o is not None for o in scan_log.odometry)),
        "odometry_source": scan_log.odometry_source,
        "icp_used": result.icp_used,
        "odometry_scale": {"forward": result.odometry_scale[0], "turning": result.odometry_scale[1]},
        "wheels_against_icp": {
            "step_scale": result.wheels[0],
            "heading_drift_deg_per_m": math.degrees(result.wheels[1]),
        },
        "loop_closures": [
            {"earlier": c.earlier, "later": c.later, "accepted": c.accepted, "reason": c.reason}
            for c in result.closures
        ],
        "path_m": float(steps.sum()),
        "revisits": revisits(result, scan_log),
        "seconds_total": result.seconds,
    }


def revisits(result: ScanMap, scan_log: ScanLog) -> dict:
    """Where the path returns (scan_consistency.revisit_pairs by our poses), the share of the later
    scans' points within ``gate_m`` of the earlier's: placed by our poses, and by the poses the log
    carries where it has them (a corrected log's reference); None without pairs or poses."""
    pairs = scan_consistency.revisit_pairs(result.poses, scan_log.stamps * 1e-9)
    gate = scan_consistency.GATE_M

    def share(poses) -> float | None:
        return None if poses is None or not pairs else scan_consistency.consistency(scan_log.scans, poses, pairs, gate)

    logged = None if scan_log.reference is None else np.array([se2.from_xytheta(*p) for p in scan_log.reference])
    return {"pairs": len(pairs), "gate_m": gate, "ours": share(result.poses), "log_poses": share(logged)}
