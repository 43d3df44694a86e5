"""The paper's experiments as a user runs them: `platoon-slam experiment all` (hallway, sand pit,
error growth, lava tube, each with its default seeds, 2 worker processes), with the default
(rigid panel) settings and with the paper's panel error, their wall times and the index's
headline figures beside the paper's.

    python benchmarks/bench_experiments.py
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

ABOUT = """Each experiment with its default seeds, 2 workers; issue 5 asks for all in < 30 min. "paper's
noise": `--config configs/paper.yaml --mapping configs/paper-mapping.yaml` (the panel sways, ≈ 2 cm).
The tube lengths are against the true centreline, whose last ≈ 0.2 m no map of these scans contains."""
CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PROFILES = {
    "default": [],
    "paper's noise": ["--config", str(CONFIGS / "paper.yaml"), "--mapping", str(CONFIGS / "paper-mapping.yaml")],
}


def run_all(extra: list[str]) -> tuple[float, list[list[str]], str]:
    """Wall seconds, the headline rows (figure, ours, the paper's) and each experiment's seeds and time."""
    from platoon_slam import experiments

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
            rows += [list(row) for row in experiments.get(name).headline(saved)]
            took.append(f"{name} {len(saved['seeds'])} seeds {saved['seconds']:.0f} s")
    return wall, rows, "; ".join(took)


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    runs = {profile: run_all(extra) for profile, extra in PROFILES.items()}
    (_, default, _), (_, paper, _) = runs.values()
    rows = [[figure, ours, noisy, published] for (figure, ours, published), (_, noisy, _) in zip(default, paper)]
    results = Results("experiments", "The paper's experiments: `platoon-slam experiment all`", ABOUT)
    results.table(["figure", "ours (mean ± std over seeds)", "ours, paper's noise", "the paper"], rows)
    for profile, (wall, _, took) in runs.items():
        results.note(f"{profile}: {wall:.0f} s wall ({took}); target < 30 min {'✔' if wall < 1800 else '✘'}.")
    results.save()


if __name__ == "__main__":
    main()
