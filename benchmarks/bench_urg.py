"""The single-robot 2D mode on the two BreezySLAM / CoreSLAM URG-04LX logs (issue 6). They have
no ground truth, so the figure is loop consistency where the path returns: for every pair of
scans at least 30 s apart whose mapped poses (ours, full mode) are within 1 m and 60 degrees,
the fraction of the later scan's points within 0.1 m of the earlier scan's, both placed by the
trajectory being assessed. The same pairs score wheel odometry alone, ICP alone and ours.

    python benchmarks/bench_urg.py [--data ../shared/data/urg04lx] [--images docs/images]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from results import Results

DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    / "urg04lx"
)
ABOUT = """The BreezySLAM URG-04LX logs. No ground truth: the share of a scan's points within 0.1 m of an
earlier scan's (≥ 30 s apart, within 1 m and 60° by our poses), the same pairs in every row.
Maps: [exp1](images/urg04lx_exp1.png), [exp2](images/urg04lx_exp2.png)."""


def main() -> None:
    from platoon_slam.mapping.scan_consistency import consistency, revisit_pairs
    from platoon_slam.geometry import se2
    from platoon_slam.modes.single_robot import map_scans, read_log

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="*", default=["exp1", "exp2"])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--images", type=Path, help="write each log's map beside its wheel-odometry map here")
    args = parser.parse_args()
    results = Results("urg", "URG-04LX logs (the paper's laser family) in the single-robot mode", ABOUT)
    rows = []
    for name in args.logs:
        scan_log = read_log(args.data / f"{name}.dat")
        ours = map_scans(scan_log.scans, scan_log.odometry, scan_log.stamps, calibrate=True)
        icp_only = map_scans(scan_log.scans, [None] * len(scan_log.scans), scan_log.stamps)
        wheels = np.array([se2.from_xytheta(*p) for p in scan_log.odometry])
        pairs = revisit_pairs(ours.poses, scan_log.stamps * 1e-9)
        for label, poses, result in (
            ("wheel odometry", wheels, None),
            ("ICP alone", icp_only.poses, icp_only),
            ("ours (odometry, ICP, closures)", ours.poses, ours),
        ):
            path = float(np.linalg.norm(np.diff(poses[:, :2, 2], axis=0), axis=1).sum())
            gap = float(np.linalg.norm(poses[-1, :2, 2] - poses[0, :2, 2]))
            closures = "—" if result is None else f"{sum(c.accepted for c in result.closures)} / {len(result.closures)}"
            seconds = "—" if result is None else f"{result.seconds:.0f}"
            log = f"{name} ({len(scan_log.scans)} scans, {len(pairs)} pairs)" if result is None else name
            score = consistency(scan_log.scans, poses, pairs)  # within scan_consistency.GATE_M, 0.1 m
            rows.append([log, label, f"{score:.1%}", f"{path:.1f}", f"{gap:.2f}", closures, seconds])
        if args.images:
            from platoon_slam.outputs.figures import scan_maps

            maps = {"wheel odometry (BreezySLAM's geometry)": wheels, "ours": ours.poses}
            print("wrote", scan_maps(args.images / f"urg04lx_{name}", name, scan_log.scans, maps), file=sys.stderr)
    columns = [
        "log",
        "poses",
        "points within 0.1 m on revisits",
        "path (m)",
        "end to start (m)",
        "closures accepted / candidates",
        "seconds",
    ]
    results.table(columns, rows)
    results.save()


if __name__ == "__main__":
    main()
