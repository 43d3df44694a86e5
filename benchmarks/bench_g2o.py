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
import statistics
from pathlib import Path

from results import Results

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
ABOUT = """GTSAM Levenberg–Marquardt (tolerances 1e-10 / 1e-12, ≤ 200 iterations); "SE-Sync" rows weigh the
edges as SE-Sync does and compare with Rosen et al.'s optima (IJRR 2019, 4 digits), "g2o chi²" with
the data's 1.2387. Starts: the file's vertices, the odometry chained, or GTSAM's chordal relaxation."""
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
    rows, worst = [], 0.0
    for name, weights, published in PUBLISHED:
        graph = g2o.read(args.data / f"{name}.g2o")
        measure = pose_graph.sesync_objective if weights == "sesync" else pose_graph.g2o_chi2
        own = "odometry" if graph.chained else "file"
        cells, poses = [], 0
        for start in (own, "chordal"):
            runs = [pose_graph.optimize(graph, weights, start) for _ in range(args.repeats)]
            difference = 100 * (measure(graph, runs[0].poses) - published) / published
            seconds = statistics.median(r.seconds for r in runs)
            cells.append(f"{runs[0].iterations}, {seconds:.2f} s, {difference:+.3f} %")
            poses = len(runs[0].poses)
            worst = max(worst, abs(difference)) if start == "chordal" else worst
        label = "SE-Sync" if weights == "sesync" else "g2o chi²"
        row = [name, graph.dim, poses, len(graph.edges), label, f"{published:g}", own, *cells]
        rows.append(row)
    results = Results("g2o", "Pose-graph back-end on the g2o benchmarks", ABOUT)
    columns = [
        "graph",
        "D",
        "poses",
        "edges",
        "objective",
        "published",
        "start",
        "iterations, time, difference",
        "from chordal: iterations, time, difference",
    ]
    results.table(columns, rows)
    results.note(
        f"From the chordal start every graph is within {worst:.3f} % of its published optimum; "
        f"times are medians of {args.repeats} runs."
    )
    results.save()


if __name__ == "__main__":
    main()
