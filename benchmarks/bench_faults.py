"""Fault injection (issue 7): the hallway loop and a 200 m tube, each seed mapped clean and
with a mix of faults put into the same recording (10 % of cycles with the panel blinded, 5 %
with corrupted sweep scans, 2 slip bursts of 3 cycles; simulation/faults.py). The default
6-DoF graph's end error clean and faulty, per seed and the ratio of the means (target: the
faulty within +25 %).

    python benchmarks/bench_faults.py [--seeds 5] [--workers 2]
"""

from __future__ import annotations

import platform
import statistics
import tempfile
import time
from pathlib import Path

from bench_methods import mean_std, rows_of, seeded_parser

WORLDS = {"hallway": {"world": {"type": "hallway"}}, "tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}}}
MIX = {"panel_dropout": 0.10, "corrupt_scan": 0.05, "slip_bursts": 2}


def run(args) -> list[dict]:
    world_name, seed = args
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.evaluation.report import evaluate
    from platoon_slam.io.outputs import write_outputs
    from platoon_slam.pipeline import map_recording
    from platoon_slam.simulation.faults import FaultPlan, inject
    from platoon_slam.simulation.run import simulate

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        clean, faulty = Path(tmp) / "clean.mcap", Path(tmp) / "faulty.mcap"
        simulate(validate({"seed": seed, **WORLDS[world_name]}), clean)
        where = inject(clean, faulty, FaultPlan(seed=seed, **MIX))
        for label, bag in (("clean", clean), ("faulty", faulty)):
            out = Path(tmp) / label
            result = map_recording(bag, MappingConfig())
            write_outputs(result, out)
            lead = evaluate(clean, out)["lead"]  # ground truth from the clean copy (the same)
            missing = sorted(c.index for c in result.cycles if c.T_F_L_1 is None and c.index > 0)
            rows.append({"world": world_name, "seed": seed, "run": label, "end_error_m": lead["end_error_m"],
                         "path_m": lead["true_path_m"], "faults": sum(len(v) for v in where.values()) if label == "faulty" else 0,
                         "no_step1_panel": len(missing)})
    return rows


def main() -> None:
    args = seeded_parser(__doc__.split("\n\n")[0]).parse_args()
    started = time.perf_counter()
    jobs = [(w, s) for w in WORLDS for s in range(args.seeds)]
    rows = rows_of(run, jobs, args.workers)
    print(f"{platform.node()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"{time.perf_counter() - started:.0f} s")
    print("| world | seed | clean end error (m) | faulty end error (m) | faults injected | cycles without a step-1 panel |")
    print("|---|---:|---:|---:|---:|---:|")
    for w, s in jobs:
        clean = next(r for r in rows if (r["world"], r["seed"], r["run"]) == (w, s, "clean"))
        faulty = next(r for r in rows if (r["world"], r["seed"], r["run"]) == (w, s, "faulty"))
        print(f"| {w} | {s} | {clean['end_error_m']:.3f} | {faulty['end_error_m']:.3f} | {faulty['faults']} | "
              f"{clean['no_step1_panel']} → {faulty['no_step1_panel']} |")
    print("| world | clean (mean ± sd) | faulty | faulty / clean |")
    print("|---|---:|---:|---:|")
    for w in WORLDS:
        c = [r["end_error_m"] for r in rows if r["world"] == w and r["run"] == "clean"]
        f = [r["end_error_m"] for r in rows if r["world"] == w and r["run"] == "faulty"]
        print(f"| {w} | {mean_std(c)} | {mean_std(f)} | {statistics.mean(f) / statistics.mean(c):.2f} |")


if __name__ == "__main__":
    main()
