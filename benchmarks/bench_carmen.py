"""The single-robot 2D mode on the CARMEN benchmark logs (issue 6): the trajectory against
the logs' corrected poses (a reference SLAM solution, not ground truth), beside the log's own
ODOM poses: ATE after an SE(2) alignment, mean translational RPE over 1 m and 10 m of path,
the loop closures accepted, and the time.

    python benchmarks/bench_carmen.py [LOG ...] [--data ../shared/data/carmen]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from results import Results

ABOUT = """The single-robot 2D mode on the CARMEN logs against each log's corrected poses (a reference
SLAM solution, not ground truth): ATE after an SE(2) alignment, mean translational RPE over 1 m and
10 m of path. "the log's ODOM" follows the reference to a few centimetres in these corrected logs
(docs/real-data.md): it is not raw odometry. Maps: [seattle](images/carmen_seattle.png),
[aces](images/carmen_aces.png)."""

LOGS = [
    "aces",
    "csail",
    "freiburg-079",
    "freiburg-101",
    "freiburg-campus",
    "infinite-corridor",
    "seattle",
    "orebro",
    "belgioioso",
    "fhw",
    "edmonton",
    "acapulco",
]
DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "carmen"
)


def _errors(est: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    """ATE, and mean translational RPE over 1 m and 10 m of the reference path (m)."""
    from platoon_slam.evaluation import metrics

    rpe1, rpe10 = (float(np.mean(metrics.rpe_translation(est, ref, d))) for d in (1.0, 10.0))
    return metrics.ate_rmse(est, ref), rpe1, rpe10


def main() -> None:
    from platoon_slam.geometry import se2, se3
    from platoon_slam.modes.single_robot import map_scans, read_log

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="*", default=LOGS)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--local-map-scans", type=int, help="override single_robot.local_map_scans")
    parser.add_argument("--loop-max-rmse", type=float, help="override single_robot.graph.loop.max_rmse_m (m)")
    parser.add_argument("--images", type=Path, help="write each log's map beside the map at its corrected poses here")
    parser.add_argument(
        "--calibrate", action="store_true", help="scale ODOM onto ICP's steps first (as for URG encoder ticks)"
    )
    args = parser.parse_args()
    from platoon_slam.config import ScanMappingConfig

    cfg = ScanMappingConfig()
    if args.local_map_scans is not None:
        cfg = cfg.model_copy(update={"local_map_scans": args.local_map_scans})
    if args.loop_max_rmse is not None:
        loop = cfg.graph.loop.model_copy(update={"max_rmse_m": args.loop_max_rmse})
        cfg = cfg.model_copy(update={"graph": cfg.graph.model_copy(update={"loop": loop})})
    rows = []
    for name in args.logs:
        scan_log = read_log(args.data / f"{name}-corrected.log.gz")
        ref = se3.from_se2(np.array([se2.from_xytheta(*p) for p in scan_log.reference]))
        odom = se3.from_se2(np.array([se2.from_xytheta(*p) for p in scan_log.odometry]))
        result = map_scans(scan_log.scans, scan_log.odometry, scan_log.stamps, cfg, calibrate=args.calibrate)
        accepted = sum(c.accepted for c in result.closures)
        pairs = zip(_errors(odom, ref), _errors(se3.from_se2(result.poses), ref))
        figures = [f"{theirs:.3f} / {ours:.3f}" for theirs, ours in pairs]
        extra = f"{result.icp_used}, {accepted}/{len(result.closures)}, {result.seconds:.0f}"
        rows.append([name, str(len(scan_log.scans)), *figures, extra])
        print(" | ".join(rows[-1]), file=sys.stderr, flush=True)
        if args.images:
            from platoon_slam.outputs.figures import scan_maps

            corrected = np.array([se2.from_xytheta(*p) for p in scan_log.reference])
            maps = {"the log's corrected poses": corrected, "ours": result.poses}
            print("wrote", scan_maps(args.images / f"carmen_{name}", name, scan_log.scans, maps), file=sys.stderr)
    results = Results("carmen", "Real 2D logs in the single-robot mode (CARMEN)", ABOUT)
    columns = [
        "log",
        "scans",
        "ATE (m), ODOM / ours",
        "RPE over 1 m (m)",
        "RPE over 10 m (m)",
        "ours: ICP used, closures accepted/candidates, seconds",
    ]
    results.table(columns, rows)
    results.note(
        f"local_map_scans {cfg.local_map_scans}, loop.max_rmse_m {cfg.graph.loop.max_rmse_m} m, "
        f"odometry scaled onto ICP: {'yes' if args.calibrate else 'no'}."
    )
    results.save()


if __name__ == "__main__":
    main()
