"""The stop-and-go 3D mode's map folder: trajectory, initial poses, map, summary, manifest."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from . import figures
from ..formats import atomic, manifest, pointcloud, tum
from ..modes.stop_and_go import StopAndGoMap
from ..modes.result import STOP_AND_GO


def write_outputs(result: StopAndGoMap, scans: list, source, out, overwrite: bool = False) -> dict:
    """The scanner's trajectory (TUM, stamped with the scan numbers: 3DTK scans have no time),
    the initial poses (TUM), the map (PLY, PCD, a top-view PNG), summary.json and the manifest;
    another run's outputs in ``out`` are refused, or replaced with ``overwrite``."""
    out = Path(out)
    manifest.prepare(out, overwrite)
    stamps = np.array([s.index for s in scans], float)
    paths = {
        "trajectory": out / "scanner.tum",
        "initial": out / "initial.tum",
        "map_ply": out / "map.ply",
        "map_pcd": out / "map.pcd",
        "map_png": out / "map_top.png",
        "summary": out / "summary.json",
    }
    tum.write(paths["trajectory"], stamps, result.poses)
    tum.write(paths["initial"], stamps, result.initial)
    pointcloud.write_ply(paths["map_ply"], result.cloud)
    pointcloud.write_pcd(paths["map_pcd"], result.cloud)
    figures.map_top(
        out / "map_top", result.cloud, {"scanner": result.poses[:, :3, 3]}, f"map of {Path(source).name}, from above"
    )
    paths["map_svg"] = out / "map_top.svg"
    atomic.write_text(paths["summary"], json.dumps(summary(result, source), indent=2) + "\n")
    paths["manifest"] = manifest.start(out, paths, STOP_AND_GO, str(source))
    return paths


def summary(result: StopAndGoMap, source) -> dict:
    steps = np.linalg.norm(np.diff(result.poses[:, :3, 3], axis=0), axis=1)
    return {
        "mode": STOP_AND_GO,
        "version": __version__,
        "scans_folder": str(source),
        "scans": len(result.poses),
        "points_read": result.points,
        "registrations_used": result.used,
        "loop_closures": {"accepted": [list(c) for c in result.closures], "candidates": result.candidates},
        "consistency": _figures(result.consistency),
        "revisits": _figures(result.revisits),
        "revisit_pairs": [list(p) for p in result.revisit_pairs],
        "map_points": int(len(result.cloud)),
        "path_m": float(steps.sum()),
        "seconds_total": result.seconds,
    }


def _figures(consistency: dict) -> dict:
    """Each pose set's (median |residual|, matched fraction), named; a figure without pairs is null."""
    return {
        name: {"median_residual_m": None if math.isnan(median) else median, "matched_fraction": matched}
        for name, (median, matched) in consistency.items()
    }
