"""The stop-and-go 3D mode on hannover1 (469 real 3D scans, issues 6 and 21): map consistency
(each scan's point-to-plane residual against the previous scan's surfaces, and the fraction of
its points within 0.2 m of one; the same against an earlier pass's scan where the path returns)
with the file's initial poses, our chain's before loop closure and ours, registrations and loop
closures used, time and peak memory.

    python benchmarks/bench_hannover.py [--data DIR] [--scans N] [--out DIR] [--images docs/images]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from pathlib import Path

import numpy as np
from results import Results

ABOUT = """469 real 3D scans of a campus, no IMU, no ground truth: each scan's point-to-plane residual against the
previous scan, and against an earlier pass's where the path returns (the nearest within 3 m, 10+ scans
back, by our poses; the same pairs in every row). Top views: [ours](images/hannover1_mapped.png),
[the chain's](images/hannover1_chain.png), [the file's](images/hannover1_initial.png)."""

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
    parser.add_argument("--out", type=Path, help="write the map (PLY) and the trajectories (TUM) here")
    parser.add_argument("--images", type=Path, help="draw the top views of the three pose sets here")
    args = parser.parse_args()
    scans = threedtk.scans(args.data)[: args.scans]
    started = time.perf_counter()
    result = map_scans(scans)
    seconds = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    results = Results("hannover", "hannover1: real 3D scans in the stop-and-go 3D mode", ABOUT)
    names = {"initial": "initial (the file's)", "chain": "registration chain", "mapped": "ours, loops closed"}
    rows = [[label, *_cells(result.consistency[name]), *_cells(result.revisits[name])] for name, label in names.items()]
    columns = [
        "poses",
        "previous scan: median residual (m)",
        "within 0.2 m",
        "earlier pass: median residual (m)",
        "within 0.2 m",
    ]
    results.table(columns, rows)
    results.note(
        f"{len(scans)} scans, {result.points:,} points, registrations used {result.used} of {len(scans) - 1}, "
        f"{seconds:.0f} s ({1000 * seconds / len(scans):.0f} ms a scan), peak {peak:,.0f} MB."
    )
    results.note(
        f"Loop closures: {len(result.closures)} kept in 3D of {result.candidates} judged in the plane; "
        f"{len(result.revisit_pairs)} revisit pairs scored."
    )
    results.save()
    if args.out is not None:
        from platoon_slam.formats import pointcloud, tum

        args.out.mkdir(parents=True, exist_ok=True)
        pointcloud.write_ply(args.out / "map.ply", result.cloud)
        stamps = np.arange(len(scans), dtype=float)
        tum.write(args.out / "mapped.tum", stamps, result.poses)
        tum.write(args.out / "initial.tum", stamps, result.initial)
        tum.write(args.out / "chain.tum", stamps, result.chain)

    if args.images is not None:
        _draw(args.images, scans, {"initial": result.initial, "chain": result.chain, "mapped": result.poses})


def _draw(folder: Path, scans: list, poses: dict) -> None:
    """hannover1_<name>.png: each pose set's map from above (scans thinned to 0.2 m voxels)."""
    from platoon_slam.geometry import se3
    from platoon_slam.mapping.point_map import voxel_downsample
    from platoon_slam.outputs import figures

    local = [voxel_downsample(scan.points(), 0.2) for scan in scans]
    folder.mkdir(parents=True, exist_ok=True)
    for name, P in poses.items():
        cloud = voxel_downsample(np.vstack([se3.transform_points(T, p) for T, p in zip(P, local)]), 0.2)
        figures.map_top(folder / f"hannover1_{name}", cloud, {"scanner": P[:, :3, 3]}, f"hannover1, {name} poses")


def _cells(figure: tuple[float, float]) -> list[str]:
    median, matched = figure
    return [f"{median:.4f}", f"{100 * matched:.1f} %"]


if __name__ == "__main__":
    main()
