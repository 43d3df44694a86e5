"""The pose-graph back-end on the standard g2o benchmarks, against their published optima
(issue 6): the objective reached, its difference from the published optimum, iterations and
time, from the file's own start (or chained odometry where the file has no vertices) and from
GTSAM's chordal relaxation.

Published optima (../shared/data/README.md): SE-Sync's objective (Rosen et al., IJRR 38(2-3),
2019, Tables 1-2) and, for the parking garage, g2o's chi-squared.

    python benchmarks/bench_g2o.py [--data ../shared/data/g2o] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

# (file, objective, published optimum)
PUBLISHED = [
    ("manhattan", "sesync", 6.432e3),
    ("CSAIL", "sesync", 3.170e1),
    ("ais2klinik", "sesync", 1.885e2),
    ("parking-garage", "sesync", 1.263e0),
    ("parking-garage", "file", 1.2387),
    ("torus3D", "sesync", 2.423e4),
    ("cubicle", "sesync", 7.171e2),
]
DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "g2o"
)


def main() -> None:
    from platoon_slam.datasets import g2o
    from platoon_slam.graph import pose_graph

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--repeats", type=int, default=3, help="timed runs; the median is reported")
    args = parser.parse_args()
    print(
        f"{platform.node()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"median of {args.repeats}"
    )
    print("| graph | D | poses | edges | objective | start | iterations | seconds | reached | published | difference |")
    print("|---|---:|---:|---:|---|---|---:|---:|---:|---:|---:|")
    for name, weights, published in PUBLISHED:
        graph = g2o.read(args.data / f"{name}.g2o")
        measure = pose_graph.sesync_objective if weights == "sesync" else pose_graph.g2o_chi2
        label = "SE-Sync" if weights == "sesync" else "g2o chi²"
        own = "odometry" if graph.chained else "file"
        for start in dict.fromkeys([own, "chordal"]):
            runs = [pose_graph.optimize(graph, weights, start) for _ in range(args.repeats)]
            reached = measure(graph, runs[0].poses)
            seconds = statistics.median(r.seconds for r in runs)
            print(
                f"| {name} | {graph.dim} | {len(runs[0].poses)} | {len(graph.edges)} | {label} | {start} | "
                f"{runs[0].iterations} | {seconds:.2f} | {reached:.6g} | {published:g} | "
                f"{100 * (reached - published) / published:+.3f} % |",
                flush=True,
            )


if __name__ == "__main__":
    main()
