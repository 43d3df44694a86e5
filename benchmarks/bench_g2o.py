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
ABOUT = """GTSAM 4.2 Levenberg–Marquardt, relative and absolute error tolerances 1e-10 / 1e-12, at
most 200 iterations; seconds are the median of the repeats and include the chordal start where it
is used. "SE-Sync" rows weigh the edges as SE-Sync's objective does and report that objective at
our optimum against Rosen et al.'s (IJRR 2019, Tables 1–2, 4 significant digits, hence small
negative differences); the "g2o chi²" row weighs them as the file says and reports g2o's chi²
against the data's published 1.2387. "file" starts from the file's vertices, "odometry" from the
odometry edges chained (files without vertices), "chordal" from GTSAM's chordal relaxation (LAGO
in 2D, `InitializePose3` in 3D). torus3D's vertices are its odometry chained, where
Levenberg–Marquardt stalls in a local minimum: hence `platoon-slam optimize --start chordal`."""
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
        label = "SE-Sync" if weights == "sesync" else "g2o chi²"
        own = "odometry" if graph.chained else "file"
        for start in dict.fromkeys([own, "chordal"]):
            runs = [pose_graph.optimize(graph, weights, start) for _ in range(args.repeats)]
            reached = measure(graph, runs[0].poses)
            seconds = statistics.median(r.seconds for r in runs)
            difference = 100 * (reached - published) / published
            worst = max(worst, abs(difference)) if start == "chordal" else worst
            rows.append(
                [
                    name,
                    graph.dim,
                    len(runs[0].poses),
                    len(graph.edges),
                    label,
                    start,
                    runs[0].iterations,
                    f"{seconds:.2f}",
                    f"{reached:.6g}",
                    f"{published:g}",
                    f"{difference:+.3f} %",
                ]
            )
    results = Results("g2o", "Pose-graph back-end on the g2o benchmarks", ABOUT)
    columns = [
        "graph",
        "D",
        "poses",
        "edges",
        "objective",
        "start",
        "iterations",
        "seconds",
        "reached",
        "published",
        "difference",
    ]
    results.table(columns, rows)
    results.note(
        f"From the chordal start every graph is within {worst:.3f} % of its published optimum; "
        f"seconds are medians of {args.repeats} runs."
    )
    results.save()


if __name__ == "__main__":
    main()
