"""The paper's experiments in simulation: odometry, platoon (Eqs. 1-4), platoon-icp and the
fused graph (beyond the paper) on the
hallway loop (85 scans) and the 32 m lava tube (37 scans), over several seeds.

    python benchmarks/bench_methods.py [--seeds 5] [--workers 2]

Each seed simulates both worlds with the default sensor and terrain settings, maps every
recording with every method, evaluates against ground truth and prints mean +- std.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

WORLDS = {
    "hallway": {"world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}},
    "lava tube 32 m": {},
}
METHODS = ("odometry", "platoon", "platoon-icp", "graph")
PAPER = {  # Huang et al., Sec. 4.1 and 4.3
    ("hallway", "platoon"): "≈ 5 m end error",
    ("hallway", "platoon-icp"): "0.63 m end error",
    ("lava tube 32 m", "platoon-icp"): "length 30.97 of 32 m (−1.03 m)",
}


def run_seed(args) -> list[dict]:
    world_name, seed, profile = args
    from platoon_slam.config import MappingConfig, merge, validate
    from platoon_slam.evaluation.report import evaluate
    from platoon_slam.io.outputs import summary, write_outputs
    from platoon_slam.pipeline import map_recording
    from platoon_slam.simulation.run import simulate

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "run.mcap"
        simulate(validate(merge({"seed": seed, **WORLDS[world_name]}, profile)), bag)
        for method in METHODS:
            t = time.perf_counter()
            result = map_recording(bag, MappingConfig(method=method))
            seconds = time.perf_counter() - t
            out = Path(tmp) / method
            write_outputs(result, out)
            report = evaluate(bag, out)
            s = summary(result)
            rows.append({
                "world": world_name, "seed": seed, "method": method,
                "end_error_m": report["lead"]["end_error_m"], "ate_m": report["lead"]["ate_rmse_m"],
                "rpe_m": report["lead"]["rpe_1m_rmse_m"], "path_error_m": report["lead"]["path_error_m"],
                "tube_length_error_m": report.get("tube_length", {}).get("error_m", float("nan")),
                "map_median_m": report["map"]["median_m"], "seconds": seconds,
                "ms_per_cycle_first": 1000 * s["seconds_per_cycle_first_10"],
                "ms_per_cycle_last": 1000 * s["seconds_per_cycle_last_10"],
            })
    return rows


def _ms(values) -> str:
    values = [v for v in values if v == v]
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--profile", type=Path, help="YAML merged into every simulation (e.g. configs/paper.yaml)")
    args = parser.parse_args()
    import yaml

    profile = yaml.safe_load(args.profile.read_text()) if args.profile else {}
    jobs = [(w, s, profile) for w in WORLDS for s in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = [r for batch in pool.map(run_seed, jobs) for r in batch]
    print(f"# {time.strftime('%Y-%m-%d')}, {platform.machine()}, Python {platform.python_version()}, "
          f"seeds 0..{args.seeds - 1}, profile {args.profile or 'default'}, mean ± std (lead robot)")
    print("\n| world | method | end error (m) | ATE (m) | RPE 1 m (m) | tube length error (m) | map median (m) | "
          "map time (s) | ms/cycle first 10 → last 10 | paper |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for world in WORLDS:
        for method in METHODS:
            sel = [r for r in rows if r["world"] == world and r["method"] == method]
            col = lambda k: _ms([r[k] for r in sel])  # noqa: E731
            per_cycle = f"{statistics.median(r['ms_per_cycle_first'] for r in sel):.0f} → {statistics.median(r['ms_per_cycle_last'] for r in sel):.0f}"
            print(f"| {world} | {method} | {col('end_error_m')} | {col('ate_m')} | {col('rpe_m')} | "
                  f"{col('tube_length_error_m')} | {col('map_median_m')} | {col('seconds')} | {per_cycle} | "
                  f"{PAPER.get((world, method), '')} |")


if __name__ == "__main__":
    main()
