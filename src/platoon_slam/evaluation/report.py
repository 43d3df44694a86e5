"""`platoon-slam evaluate`: a map folder against the recording's ground truth, or against
reference poses (a log's own, or a TUM file)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Optional

import numpy as np

from .. import mounts, topics
from ..formats import atomic, manifest
from ..config import MappingConfig
from ..datasets import Recording
from ..datasets.cycles import read_cycles
from ..mapping.point_map import PointMap
from ..sensors import tilt_scan
from ..errors import PlatoonSlamError
from ..geometry import rotations, se3
from ..geometry.polyline import path_lengths
from ..formats import relations as relation_file
from ..formats import tum
from .. import stamps as timestamps
from ..modes.result import PLATOON, SINGLE_ROBOT
from ..outputs.map_folder import read as read_map_folder
from . import metrics

log = logging.getLogger(__name__)


def ground_truth_poses(rec: Recording, robot: str) -> tuple[np.ndarray, np.ndarray]:
    stamps, poses = [], []
    for _, _, msg in rec.ground_truth_messages([topics.gt_pose(robot)]):
        p, q = msg.pose.position, msg.pose.orientation
        stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        poses.append(se3.from_rt(rotations.from_quaternion([q.x, q.y, q.z, q.w]), [p.x, p.y, p.z]))
    if not stamps:
        raise PlatoonSlamError(
            f"{rec.path}: no ground truth for {robot} ({topics.gt_pose(robot)}); "
            "only simulated recordings can be evaluated this way"
        )
    return np.array(stamps), np.array(poses)


def associate(stamps: np.ndarray, gt_stamps: np.ndarray, gt_poses: np.ndarray, max_dt: float = 0.15) -> np.ndarray:
    """The ground-truth pose at each stamp (nearest in time, within ``max_dt``)."""
    idx = np.clip(np.searchsorted(gt_stamps, stamps), 1, len(gt_stamps) - 1)
    idx = np.where(np.abs(gt_stamps[idx - 1] - stamps) < np.abs(gt_stamps[idx] - stamps), idx - 1, idx)
    if np.any(np.abs(gt_stamps[idx] - stamps) > max_dt):
        raise PlatoonSlamError("trajectory stamps do not match the recording's ground truth (wrong recording?)")
    return gt_poses[idx]


def world_of(rec: Recording):
    """Regenerate the simulated world from the spec stored under /ground_truth/world."""
    from ..config import WORLD_TYPES
    from ..simulation.worlds import build_world

    for _, _, msg in rec.ground_truth_messages([topics.GT_WORLD]):
        spec = dict(json.loads(msg.data)["spec"])
        kind, seed = spec.pop("type"), spec.pop("seed")
        return build_world(WORLD_TYPES[kind].model_validate({"type": kind, **spec}), seed)
    return None


def evaluate(
    source: Path | str,
    out_dir: Path | str,
    reference: Optional[Path | str] = None,
    relations: Optional[Path | str] = None,
) -> dict:
    """A map folder against the truth (written to its evaluation.json): a platoon's against its
    recording's ground truth (``source``); any folder's scanning trajectory against reference
    poses, ``reference`` (a TUM file) or a log's own (a CARMEN log's corrected poses); with
    ``relations`` (a relations file, formats/relations.py), its scanning trajectory scored by
    the relations too, and against reference poses only where some are given."""
    folder = read_map_folder(out_dir)
    if relations is not None:
        report = _against_relations(Path(source), folder, reference, Path(relations))
    elif folder.mode == PLATOON and reference is None:
        report = _against_ground_truth(Path(source), folder)
    else:
        report = _against_reference(Path(source), folder, reference)
    manifest.add(
        folder.path,
        {"evaluation": atomic.write_text(folder.path / "evaluation.json", json.dumps(report, indent=2) + "\n")},
        "evaluate",
    )
    return report


def _against_reference(source: Path, folder, reference: Optional[Path | str]) -> dict:
    """The folder's scanning trajectory against reference poses, associated by stamp."""
    name = folder.scanner
    stamps, est = folder.trajectories[name]
    ref_stamps, ref_poses, what = _reference_poses(source, folder, reference)
    gt = associate(stamps * 1e-9, ref_stamps * 1e-9, ref_poses)
    return {
        "recording": str(source),
        "output": str(folder.path),
        "truth": what,
        "robots": [name],
        name: trajectory_metrics(est, gt),
    }


def _against_relations(source: Path, folder, reference: Optional[Path | str], path: Path) -> dict:
    """The scanning trajectory scored by the relations of ``path`` (Kümmerle et al. 2009), and
    against reference poses where the log or ``reference`` gives them."""
    try:
        report = _against_reference(source, folder, reference)
    except PlatoonSlamError:
        if reference is not None:
            raise
        report = {"recording": str(source), "output": str(folder.path), "robots": []}
    stamps, est = folder.trajectories[folder.scanner]
    report["relations"] = relation_metrics(stamps, est, relation_file.read(path), path)
    return report


def relation_metrics(stamps: np.ndarray, est: np.ndarray, rel, path: Path) -> dict:
    """Mean and standard deviation of the relation errors, absolute and squared, as Kümmerle et
    al. tabulate them; relations with a stamp more than a second outside the trajectory are
    counted and left out, and if that is most of them the file belongs to another log."""
    slack = 1_000_000_000
    inside = (np.minimum(rel.first, rel.second) >= stamps[0] - slack) & (
        np.maximum(rel.first, rel.second) <= stamps[-1] + slack
    )
    if inside.sum() < max(1, len(inside) // 2):
        raise PlatoonSlamError(
            f"{path}: {len(inside) - int(inside.sum())} of {len(inside)} relations lie outside the trajectory's "
            f"time span ({timestamps.to_text(stamps[0])}-{timestamps.to_text(stamps[-1])} s): relations of another log?"
        )
    trans, rot = metrics.relation_errors(stamps, est, rel.first[inside], rel.second[inside], rel.relative[inside])

    def stats(values: np.ndarray) -> dict:
        spread = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
        return {"mean": float(np.mean(values)), "std": spread}

    return {
        "file": str(path),
        "count": int(inside.sum()),
        "outside_trajectory": int(len(inside) - inside.sum()),
        "translation_m": stats(trans),
        "translation_squared_m2": stats(trans**2),
        "rotation_deg": stats(rot),
        "rotation_squared_deg2": stats(rot**2),
    }


def _reference_poses(source: Path, folder, reference: Optional[Path | str]) -> tuple[np.ndarray, np.ndarray, str]:
    """(stamps in ns, poses, what they are) to evaluate ``folder`` against."""
    if reference is not None:
        stamps, poses = tum.read(reference, nanoseconds=True)
        return stamps, poses, f"the reference poses of {Path(reference).name}"
    if folder.mode == SINGLE_ROBOT and source.is_file():
        from ..datasets.formats import Kind, identify
        from ..geometry import se2
        from ..modes.single_robot import read_log

        if identify(source) in (Kind.carmen, Kind.urg04lx):
            scan_log = read_log(source)
            if scan_log is not None and scan_log.reference is not None:
                poses = se3.from_se2(np.array([se2.from_xytheta(*p) for p in scan_log.reference]))
                return scan_log.stamps, poses, f"the poses {source.name} gives with its scans (a reference solution)"
    raise PlatoonSlamError(
        f"{source}: nothing to compare {folder.path} with: a {folder.mode} map is evaluated against "
        "reference poses: a log that holds them (CARMEN's corrected logs do), or --reference REF.tum "
        "(TUM, stamped as the map's trajectory)"
    )


def _against_ground_truth(recording: Path, folder) -> dict:
    out_dir, cfg = folder.path, folder.config
    lead, follower = cfg.lead, cfg.follower
    robots = list(folder.trajectories)  # the platoon in order, lead first
    report: dict = {
        "recording": str(recording),
        "output": str(out_dir),
        "truth": "ground truth",
        "robots": robots,
    }
    pairs = {}  # robot -> (estimate, ground truth at its stamps)
    with Recording(recording) as rec:
        for robot in robots:
            stamps, est = folder.trajectories[robot]
            pairs[robot] = (est, associate(stamps * 1e-9, *ground_truth_poses(rec, robot)))
            report[robot] = trajectory_metrics(*pairs[robot])
        report[lead].update(_end_consistency(out_dir, *pairs[lead]))
        world = world_of(rec)
        if world is not None:
            report["world"] = {"name": world.name, "centreline_m": world.length}
            est, gt = pairs[lead]
            cloud = folder.cloud
            report.update(map_accuracy(cloud, est, gt, world))
            if (out_dir / "mesh.ply").is_file():
                report["mesh"] = mesh_accuracy(out_dir / "mesh.ply", cloud, est, gt, world)
            if world.name == "hallway":  # the paper's mapped rectangle (22.59 x 17.91 m)
                true_sides = (world.spec["size_x"], world.spec["size_y"])
                sides = metrics.rectangle_sides(cloud)
                report["rectangle"] = {
                    "mapped_m": list(sides),
                    "true_m": list(true_sides),
                    "error_m": [a - b for a, b in zip(sides, true_sides)],
                }
            if not world.closed:  # the paper's tube length: measured on the map, end to end
                mapped = metrics.length_along_path(cloud, est[:, :3, 3])
                reference = reference_length(rec, cfg, lead, follower)
                report["tube_length"] = {
                    "mapped_m": mapped,
                    "true_m": world.length,
                    "error_m": mapped - world.length,
                    "reference_m": reference,
                    "error_vs_reference_m": mapped - reference,
                }
    return report


def map_accuracy(cloud: np.ndarray, est: np.ndarray, gt: np.ndarray, world) -> dict:
    """Distances of the map's points to the world's true surface: with the map anchored at the
    true start ("map": its drift counts) and fitted onto the surface as one rigid body
    ("map_fitted": its shape alone, as a map is compared with a survey), and how much of the
    true surface within the laser's reach of the true path the fitted map covers (within 5 cm)."""
    placed = se3.transform_points(metrics.start_anchor(est, gt), cloud)
    surface = metrics.Surface(world.mesh)
    fitted_T = metrics.align_to_surface(placed, surface)
    fitted = se3.transform_points(fitted_T, placed)
    return {
        "map": {"points": len(cloud), **_distance_stats(surface.nearest(placed)[0])},
        "map_fitted": {
            **_distance_stats(surface.nearest(fitted)[0]),
            "fit_deg": float(np.degrees(np.linalg.norm(rotations.so3_log(fitted_T[:3, :3])))),
            # the true surface within the laser's reach of the true path that the fitted map covers
            "coverage_5cm": metrics.coverage(world.mesh, fitted, gt[:, :3, 3]),
        },
    }


def mesh_accuracy(path: Path, cloud: np.ndarray, est: np.ndarray, gt: np.ndarray, world) -> dict:
    """Distances of the mesh's vertices on mapped surface (not its caps) to the true surface,
    anchored at the true start as the map is."""
    import trimesh

    from ..mapping.mesh import supported

    mesh: Any = trimesh.load(path, process=False)  # a Trimesh (typed as any geometry)
    on_map = supported(np.asarray(mesh.vertices), cloud)
    placed = se3.transform_points(metrics.start_anchor(est, gt), np.asarray(mesh.vertices)[on_map])
    return {
        "vertices": len(mesh.vertices),
        "on_mapped_surface": float(on_map.mean()),
        "watertight": bool(mesh.is_watertight),
        **_distance_stats(metrics.Surface(world.mesh).nearest(placed)[0]),
    }


def _distance_stats(d: np.ndarray) -> dict:
    return {"mean_m": float(d.mean()), "median_m": float(np.median(d)), "p95_m": float(np.percentile(d, 95))}


def _end_consistency(out_dir: Path, est: np.ndarray, gt: np.ndarray) -> dict:
    """The end-position error against the covariance the graph reported for it: its
    normalised estimation error squared (NEES; mean = dimension if the covariance is right)."""
    path = out_dir / "summary.json"
    cov = json.loads(path.read_text()).get("end_position_covariance_m2") if path.is_file() else None
    if cov is None:
        return {}
    cov = np.array(cov)  # in the map's axes: the true end is brought into them, not the estimate out
    error = (est[-1][:3, 3] - (se3.inverse(metrics.start_anchor(est, gt)) @ gt[-1])[:3, 3])[: len(cov)]
    return {
        "end_position_sigma_m": np.sqrt(np.diag(cov)).tolist(),
        "end_nees": float(error @ np.linalg.solve(cov, error)),
        "end_nees_dof": len(cov),
    }


def reference_length(rec: Recording, cfg: MappingConfig, lead: str, follower: str) -> float:
    """The tube length measured the same way on a map of the same sweeps placed at the true
    poses: what a perfect estimator would report. The robots never see the tube's very ends
    (the follower stands in the way of the start), so this is the fair reference; the true
    centreline length is reported beside it."""
    stamps, lead_gt = ground_truth_poses(rec, lead)
    follower_stamps, follower_gt = ground_truth_poses(rec, follower)
    T_base_tilt = mounts.T_base_tilt(cfg.platform)
    body = mounts.body_half_extents(cfg.platform, cfg.self_filter_margin)
    reference, path = PointMap(cfg.voxel), []
    for cycle in read_cycles(rec, cfg.lead, cfg.follower):
        if not cycle.sweep:
            continue
        T = associate(np.array([cycle.stamp]), stamps, lead_gt)[0]
        T_F = associate(np.array([cycle.stamp]), follower_stamps, follower_gt)[0]
        points = tilt_scan.sweep_to_base(cycle.sweep, T_base_tilt)
        points = tilt_scan.crop_box(points, np.eye(4), body)
        points = tilt_scan.crop_box(points, se3.inverse(T) @ T_F, body)  # as the mapper leaves both robots out
        reference.add(se3.transform_points(T, points))
        path.append(T[:3, 3])
    return metrics.length_along_path(reference.points(), np.array(path))


def trajectory_metrics(est: np.ndarray, gt: np.ndarray) -> dict:
    length_gt = float(path_lengths(gt)[-1])
    rpe = metrics.rpe_translation(est, gt, 1.0)
    end = metrics.end_error(est, gt)
    return {
        "poses": len(est),
        "end_error_m": end,
        "end_error_percent": 100.0 * end / max(length_gt, 1e-9),
        "vertical_error_max_m": float(np.abs(metrics.vertical_errors(est, gt)).max()),
        "ate_rmse_m": metrics.ate_rmse(est, gt),
        "rpe_1m_rmse_m": float(np.sqrt(np.mean(rpe**2))) if len(rpe) else float("nan"),
        "path_m": float(path_lengths(est)[-1]),
        "true_path_m": length_gt,
        "path_error_m": float(path_lengths(est)[-1]) - length_gt,
    }
