"""The stop-and-go 3D mode on hannover1 (469 real 3D scans, issue 6): map consistency (each
scan's point-to-plane residual against the previous scan's surfaces, and the fraction of its
points within 0.2 m of one) with the file's initial poses and with ours, registrations used,
time and peak memory.

    python benchmarks/bench_hannover.py [--data ../shared/data/scans3d/hannover1] [--scans N]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from pathlib import Path

import numpy as np
from results import Results

ABOUT = """469 real stop-and-go 3D scans of a campus, no IMU, no ground truth: consistency of each scan with
the previous one's surfaces, with the file's initial poses and with ours. Top views:
[ours](images/hannover1_mapped.png), [the file's](images/hannover1_initial.png)."""

DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    / "scans3d"
    / "hannover1"
)


def main() -> None:
    from platoon_slam.datasets import threedtk
    from platoon_slam.modes.stop_and_go import map_scans

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--scans", type=int, help="the first N scans only")
    parser.add_argument("--out", type=Path, help="write the map (PLY) and both trajectories (TUM) here")
    args = parser.parse_args()
    scans = threedtk.scans(args.data)[: args.scans]
    started = time.perf_counter()
    result = map_scans(scans)
    seconds = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    moved = np.linalg.norm(result.poses[:, :3, 3] - result.initial[:, :3, 3], axis=1)
    results = Results("hannover", "hannover1: real 3D scans in the stop-and-go 3D mode", ABOUT)
    rows = [[name, f"{median:.4f}", f"{100 * matched:.1f} %"] for name, (median, matched) in result.consistency.items()]
    columns = ["poses", "median abs point-to-plane residual (m)", "points within 0.2 m of the previous scan's surface"]
    results.table(columns, rows)
    results.note(
        f"{len(scans)} scans, {result.points:,} points, registrations used {result.used} of {len(scans) - 1}, "
        f"{seconds:.0f} s ({1000 * seconds / len(scans):.0f} ms a scan), peak {peak:,.0f} MB."
    )
    results.note(f"Loop closures accepted: {len(result.closures)} of {result.candidates} candidates.")
    results.note(
        f"Our poses lie {np.median(moved):.1f} m (median), {moved.max():.0f} m at most from the file's initial ones."
    )
    results.save()
    if args.out is not None:
        from platoon_slam.formats import pointcloud, tum

        args.out.mkdir(parents=True, exist_ok=True)
        pointcloud.write_ply(args.out / "map.ply", result.cloud)
        stamps = np.arange(len(scans), dtype=float)
        tum.write(args.out / "mapped.tum", stamps, result.poses)
        tum.write(args.out / "initial.tum", stamps, result.initial)


if __name__ == "__main__":
    main()
