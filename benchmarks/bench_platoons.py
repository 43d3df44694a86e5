"""Platoons of N robots (issue 22): N = 2, 3, 4 on the hallway, the 32 m tube and the 200 m tube,
the lead sweeping or every robot, mapped by the default method (6-DoF graph): the end error of
every robot, the lead's error growth against N = 2 with the lead sweeping on the same seeds, map
coverage (the share of the true surface within the laser's reach of the true path with a map
point within 5 cm, the map fitted onto the surface), time per cycle and the mapper's peak memory
(its own process); and a follower lost at mid-run on the 200 m tube.

    python benchmarks/bench_platoons.py [--seeds 5] [--workers 2] [--robots 2 3 4] [--sweepers lead all] [--worlds ...]
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Results

from bench_methods import mean_std, rows_of, seeded_parser

ABOUT = """N robots, each measuring the one ahead, the default method. Growth: the lead's end error per
metre (mean ± std) and its ratio to N = 2 with the lead sweeping, on the same seeds."""

LOST_WORLD, LOST_ROBOTS, LOST = "open tube 200 m", 3, ("follower2", "follower1")  # lost at mid-run
WORLDS = {
    "hallway": {"world": {"type": "hallway"}},
    "lava tube 32 m": {"world": {"type": "lava-tube"}},
    "open tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}},
}


def _map(bag: Path, out: Path) -> tuple[float, float]:
    """`platoon-slam map` in its own process: (its wall time in s, the peak resident memory of it
    and its reader process together in MB, sampled every 0.1 s as bench_speed.py does)."""
    from bench_speed import process_tree, rss_mb

    started = time.perf_counter()
    cli = [sys.executable, "-m", "platoon_slam.cli", "--quiet", "map", str(bag), "-o", str(out)]
    with tempfile.TemporaryFile() as errors:
        child = subprocess.Popen(cli, stdout=subprocess.DEVNULL, stderr=errors)
        peak = 0.0
        while child.poll() is None:
            peak = max(peak, sum(rss_mb(pid) for pid in process_tree(child.pid)))
            time.sleep(0.1)
        if child.returncode:
            errors.seek(0)
            raise RuntimeError(f"map failed ({child.returncode}): {errors.read().decode()[-400:]}")
    return time.perf_counter() - started, peak


def run(job) -> list[dict]:
    world_name, seed, robots, sweepers = job
    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "run.mcap"
        platoon = {"robots": robots, "sweepers": sweepers}
        simulate(validate({"seed": seed, **WORLDS[world_name], "platoon": platoon}), bag)
        whole = _mapped(bag, bag, Path(tmp) / "map", world_name, seed, robots)
        rows = [{**whole, "sweepers": sweepers}] if whole else []
        if whole and world_name == LOST_WORLD and robots == LOST_ROBOTS and sweepers == "lead":
            rows += [{**_lost(bag, Path(tmp), whole, robot), "sweepers": sweepers} for robot in LOST]
    for row in rows:
        row.pop("out", None)  # a temporary folder
    return [row for row in rows if row]


def _mapped(bag: Path, truth: Path, out: Path, world_name: str, seed: int, robots: int) -> dict:
    """``bag`` mapped into ``out`` and scored against ``truth``'s ground truth: one row."""
    from platoon_slam.evaluation.report import evaluate

    try:
        seconds, peak_mb = _map(bag, out)
    except RuntimeError as err:  # reported, not fatal to the table
        print(f"N = {robots} failed on {world_name} seed {seed}: {err}")
        return {}
    report = evaluate(truth, out)
    summary = json.loads((out / "summary.json").read_text())
    lead = report["lead"]
    return {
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
        "out": str(out),
    }


def _lost(bag: Path, tmp: Path, whole: dict, robot: str) -> dict:
    """The same run with ``robot`` lost at mid-run (and those behind it): its row, with each
    remaining robot's error at the last cycle before the loss, beside the whole run's there."""
    from platoon_slam.simulation.faults import FaultPlan, inject

    faulty = tmp / f"lost-{robot}.mcap"
    plan = FaultPlan(panel_dropout=0.0, corrupt_scan=0.0, slip_bursts=0, lost_robot=robot, lost_at=0.5)
    at = inject(bag, faulty, plan)["lost_robot"][0]
    row = _mapped(faulty, bag, tmp / f"map-lost-{robot}", whole["world"], whole["seed"], whole["robots"])
    if not row:
        return {}
    robots = list(whole["end_errors_m"])
    remaining = robots[: robots.index(robot)]
    row["lost"], row["lost_at"] = robot, at
    row["at_loss_m"] = {r: _error_at(bag, Path(row["out"]), r, at) for r in remaining}
    row["whole_at_loss_m"] = {r: _error_at(bag, Path(whole["out"]), r, at) for r in remaining}
    return row


def _error_at(bag: Path, out: Path, robot: str, cycles: int) -> float:
    """The robot's position error (from the true start) at cycle ``cycles`` - 1 of the map in ``out``."""
    from platoon_slam.datasets import Recording
    from platoon_slam.evaluation import metrics
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.formats import tum

    stamps, poses = tum.read(out / f"{robot}.tum", nanoseconds=True)
    with Recording(bag) as rec:
        truth = associate(stamps[:cycles] * 1e-9, *ground_truth_poses(rec, robot))
    return metrics.end_error(poses[:cycles], truth)


COLUMNS = ["world", "N", "sweeping", "end error, lead (m)", "each robot's (m, mean)", "growth (mm/m)", "vs N = 2"]
COLUMNS += ["coverage (%)", "time per cycle (s)", "peak memory (MB)"]


def table(rows: list[dict], worlds: list[str], counts: list[int], sweepers: list[str]) -> list[list[str]]:
    out = []
    rows = [r for r in rows if "lost" not in r]
    for world in worlds:
        pair = {r["seed"]: r["growth_mm_per_m"] for r in rows if _of(r, world, 2, "lead")}
        for n in counts:
            for who in sweepers:
                sel = [r for r in rows if _of(r, world, n, who)]
                if sel:
                    out.append(_row(world, n, who, sel, pair))
    return out


def _of(row: dict, world: str, robots: int, sweepers: str) -> bool:
    return row["world"] == world and row["robots"] == robots and row.get("sweepers", "lead") == sweepers


def _row(world: str, n: int, who: str, sel: list[dict], pair: dict) -> list:
    robots = list(sel[0]["end_errors_m"])
    each = " / ".join(f"{statistics.mean(r['end_errors_m'][robot] for r in sel):.3f}" for robot in robots)
    ratios = [r["growth_mm_per_m"] / pair[r["seed"]] for r in sel if pair.get(r["seed"])]
    return [
        world,
        n,
        who,
        mean_std([r["end_errors_m"]["lead"] for r in sel]),
        each,
        mean_std([r["growth_mm_per_m"] for r in sel], 2),
        f"{sum(ratios) / len(ratios):.2f}" if ratios and (n, who) != (2, "lead") else "—",
        mean_std([100 * r["coverage"] for r in sel], 1),
        mean_std([r["seconds_per_cycle"] for r in sel], 3),
        f"{max(peaks):.0f}" if (peaks := [r["peak_mb"] for r in sel if "peak_mb" in r]) else "—",
    ]


LOST_COLUMNS = ["lost (at mid-run)", "cycles mapped", "robot", "error at the loss (m)", "without the loss (m)"]
LOST_COLUMNS += ["ratio", "end error (m)", "without the loss (m)"]


def lost_table(rows: list[dict]) -> list[list[str]]:
    """Each remaining robot of the platoons that lost a follower: its error where the loss came
    and at the end, beside the same seed's without the loss."""
    whole = {r["seed"]: r for r in rows if "lost" not in r and _of(r, LOST_WORLD, LOST_ROBOTS, "lead")}
    out = []
    for robot in LOST:
        sel = [r for r in rows if r.get("lost") == robot and r["seed"] in whole]
        if not sel:
            continue
        for k, kept in enumerate(sel[0]["at_loss_m"]):
            ratios = [r["at_loss_m"][kept] / r["whole_at_loss_m"][kept] for r in sel if r["whole_at_loss_m"][kept]]
            out.append(
                [
                    f"{robot} (and those behind)" if k == 0 else "",
                    f"{sel[0]['cycles']}" if k == 0 else "",
                    kept,
                    mean_std([r["at_loss_m"][kept] for r in sel]),
                    mean_std([r["whole_at_loss_m"][kept] for r in sel]),
                    f"{max(ratios):.2f} at most" if ratios else "—",
                    mean_std([r["end_errors_m"][kept] for r in sel]),
                    mean_std([whole[r["seed"]]["end_errors_m"][kept] for r in sel]),
                ]
            )
    return out


def main() -> None:
    parser = seeded_parser(__doc__)
    parser.add_argument("--robots", nargs="+", type=int, default=[2, 3, 4])
    parser.add_argument("--sweepers", nargs="+", default=["lead", "all"], choices=["lead", "all"])
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    args = parser.parse_args()
    # The longest first, so that the workers finish together.
    jobs = [
        (w, s, n, who)
        for w in reversed(args.worlds)
        for who in reversed(args.sweepers)
        for n in args.robots
        for s in range(args.seeds)
    ]
    rows = rows_of(run, jobs, args.workers)
    results = Results("platoons", "Platoons of N robots", ABOUT)
    results.table(COLUMNS, table(rows, args.worlds, args.robots, args.sweepers))
    if any("lost" in r for r in rows):
        title = f"A follower lost at mid-run, {LOST_WORLD}, N = {LOST_ROBOTS}"
        results.table(LOST_COLUMNS, lost_table(rows), title=title)
    results.note(
        f"Seeds 0–{args.seeds - 1}. Each robot's end error in platoon order (lead, follower(s)); "
        "the ratio is the mean over the seeds of each seed's growth over its N = 2 growth. Peak memory: the "
        "largest over the seeds."
    )
    results.data = rows
    results.save()


if __name__ == "__main__":
    main()
