"""The paper's experiments as a user runs them: `platoon-slam experiment all` (hallway, sand pit,
error growth, lava tube, each with its default seeds, 2 worker processes), its wall time and the
index's headline figures beside the paper's.

    python benchmarks/bench_experiments.py [--config configs/paper.yaml --mapping configs/paper-mapping.yaml]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Results

ABOUT = """Each experiment with its default seeds, 2 workers; issue 5 asks for all in < 30 min. The tube
lengths are against the true centreline, whose last ≈ 0.2 m no map of these scans contains."""


def main() -> None:
    from platoon_slam import experiments

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, help="simulation settings for every experiment")
    parser.add_argument("--mapping", type=Path, help="mapping settings for every experiment")
    args = parser.parse_args()
    extra = [
        *(["--config", str(args.config)] if args.config else []),
        *(["--mapping", str(args.mapping)] if args.mapping else []),
    ]
    with tempfile.TemporaryDirectory() as out:
        cli = Path(sys.executable).with_name("platoon-slam")
        started = time.perf_counter()
        subprocess.run(
            [str(cli), "-q", "experiment", "all", "--out", out, *extra], check=True, stdout=subprocess.DEVNULL
        )
        wall = time.perf_counter() - started
        rows, took = [], []
        for name in experiments.names():
            saved = json.loads((Path(out) / name / experiments.RESULTS).read_text())
            rows += [[label, ours, paper] for label, ours, paper in experiments.get(name).headline(saved)]
            took.append(f"{name} {len(saved['seeds'])} seeds {saved['seconds']:.0f} s")
    profile = "paper" if args.config else "default"
    results = Results(
        "experiments" if profile == "default" else "experiments_paper",
        "The paper's experiments: `platoon-slam experiment all`"
        + (" with the paper's noise" if profile == "paper" else ""),
        ABOUT,
    )
    results.table(["figure", "ours (mean ± std over seeds)", "the paper"], rows)
    results.note(f"{wall:.0f} s wall ({'; '.join(took)}); target < 30 min {'✔' if wall < 1800 else '✘'}.")
    results.save()


if __name__ == "__main__":
    main()
