"""Platoons of N robots (issue 22): N = 2, 3, 4 on the hallway, the 32 m tube and the 200 m tube,
mapped by the default method (6-DoF graph): the end error of every robot, the lead's error growth
against N = 2 on the same seeds, map coverage (the share of the true surface within the
laser's reach of the true path with a map point within 5 cm, the map fitted onto the surface),
time per cycle and the mapper's peak memory (its own process).

    python benchmarks/bench_platoons.py [--seeds 5] [--workers 2] [--robots 2 3 4] [--worlds ...]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Results

from bench_methods import mean_std, rows_of, seeded_parser

ABOUT = """N robots, each follower measuring the robot ahead, the lead sweeping; the default method.
Mean ± std over the seeds; growth: the lead's end error per metre travelled, and its ratio to N = 2."""

WORLDS = {
    "hallway": {"world": {"type": "hallway"}},
    "lava tube 32 m": {"world": {"type": "lava-tube"}},
    "open tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}},
}


def _map(bag: Path, out: Path) -> tuple[float, float]:
    """`platoon-slam map` in its own process: (its wall time in s, its peak RSS in MB)."""
    started = time.perf_counter()
    cli = [sys.executable, "-m", "platoon_slam.cli", "--quiet", "map", str(bag), "-o", str(out)]
    child = subprocess.Popen(cli, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stderr = child.stderr.read() if child.stderr is not None else b""
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise RuntimeError(f"map failed ({child.returncode}): {stderr.decode()[-400:]}")
    return time.perf_counter() - started, usage.ru_maxrss / 1024


def run(job) -> list[dict]:
    world_name, seed, robots = job
    from platoon_slam.config import validate
    from platoon_slam.evaluation.report import evaluate
    from platoon_slam.simulation.run import simulate

    with tempfile.TemporaryDirectory() as tmp:
        bag, out = Path(tmp) / "run.mcap", Path(tmp) / "map"
        simulate(validate({"seed": seed, **WORLDS[world_name], "platoon": {"robots": robots}}), bag)
        try:
            seconds, peak_mb = _map(bag, out)
        except RuntimeError as err:  # reported, not fatal to the table
            print(f"N = {robots} failed on {world_name} seed {seed}: {err}")
            return []
        report = evaluate(bag, out)
        summary = json.loads((out / "summary.json").read_text())
    lead = report["lead"]
    return [
        {
            "world": world_name,
            "seed": seed,
            "robots": robots,
            "end_errors_m": {robot: report[robot]["end_error_m"] for robot in report["robots"]},
            "path_m": lead["true_path_m"],
            "growth_mm_per_m": 1000 * lead["end_error_m"] / lead["true_path_m"],
            "coverage": report["map_fitted"]["coverage_5cm"],
            "cycles": summary["cycles"],
            "seconds": seconds,
            "seconds_per_cycle": seconds / summary["cycles"],
            "peak_mb": peak_mb,
        }
    ]


COLUMNS = ["world", "N", "end error, lead (m)", "end error, each robot (m)", "growth (mm/m)", "vs N = 2"]
COLUMNS += ["coverage (%)", "time per cycle (s)", "peak memory (MB)"]


def table(rows: list[dict], worlds: list[str], counts: list[int]) -> list[list[str]]:
    out = []
    for world in worlds:
        pair = {r["seed"]: r["growth_mm_per_m"] for r in rows if r["world"] == world and r["robots"] == 2}
        for n in counts:
            sel = [r for r in rows if r["world"] == world and r["robots"] == n]
            if not sel:
                continue
            robots = list(sel[0]["end_errors_m"])
            each = " / ".join(mean_std([r["end_errors_m"][robot] for r in sel]) for robot in robots)
            ratios = [r["growth_mm_per_m"] / pair[r["seed"]] for r in sel if pair.get(r["seed"])]
            out.append(
                [
                    world,
                    n,
                    mean_std([r["end_errors_m"]["lead"] for r in sel]),
                    each,
                    mean_std([r["growth_mm_per_m"] for r in sel], 2),
                    f"{sum(ratios) / len(ratios):.2f}" if ratios and n != 2 else "—",
                    mean_std([100 * r["coverage"] for r in sel], 1),
                    mean_std([r["seconds_per_cycle"] for r in sel], 3),
                    f"{max(r['peak_mb'] for r in sel):.0f}",
                ]
            )
    return out


def main() -> None:
    parser = seeded_parser(__doc__)
    parser.add_argument("--robots", nargs="+", type=int, default=[2, 3, 4])
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    args = parser.parse_args()
    # The longest first, so that the workers finish together.
    jobs = [(w, s, n) for w in reversed(args.worlds) for n in args.robots for s in range(args.seeds)]
    rows = rows_of(run, jobs, args.workers)
    results = Results("platoons", "Platoons of N robots", ABOUT)
    results.table(COLUMNS, table(rows, args.worlds, args.robots))
    results.note(
        f"Seeds 0–{args.seeds - 1}. Each robot's end error in platoon order (lead, follower(s)); "
        "the ratio is the mean over the seeds of each seed's growth over its N = 2 growth. Peak memory: the "
        "largest over the seeds."
    )
    results.data = rows
    results.save()


if __name__ == "__main__":
    main()
