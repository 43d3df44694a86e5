"""Where the heading goes (issue 20): each lead step's heading error as every source measured it
(the panels, the slice ICP, the 3D registration) and as the default graph solved it, against
the simulator's truth, over seeds and tube lengths.

    python benchmarks/bench_heading.py [--seeds 5] [--long-seeds 3] [--workers 2] [--worlds "lava tube 32 m" ...]

A random walk of σ per step ends ≈ σ √n off in heading; "lag-1" near 0 and "with turn" near 0
say the error is a random walk and not a bias or a scale error of the turns.
"""

from __future__ import annotations

import math
import statistics
import tempfile
from pathlib import Path

from results import Results

from bench_methods import mean_std, rows_of, seeded_parser

ABOUT = """Each lead step's heading error (the heading change a source implies, from the true pose before the
step, minus the true change), per source, on the default method (6-DoF graph); mean ± std over the
seeds of each run's figures. "σ assumed": the RMS of the σ the graph gives the factors (before the robust
kernel). The solution's σ and the steps set the end's heading walk (≈ σ √n)."""
WORLDS = {
    "lava tube 32 m": {},
    "open tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}},
    "lava tube 1 km": {"world": {"type": "lava-tube", "length": 1000.0}},
}
LONG = "lava tube 1 km"  # the longest first, so that the workers finish together
FIGURES = ("steps", "mean_deg", "sigma_deg", "assumed_sigma_deg", "lag1", "with_turn", "sum_deg")


def run(args) -> list[dict]:
    world_name, seed = args
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.evaluation.heading_budget import heading_errors
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate
    from platoon_slam.stamps import seconds

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "run.mcap"
        simulate(validate({"seed": seed, **WORLDS[world_name]}), bag)
        cfg = MappingConfig()
        result = map_recording(bag, cfg)
        stamps, _ = result.trajectory(cfg.lead)
        with Recording(bag) as rec:
            true_lead = associate(seconds(stamps), *ground_truth_poses(rec, cfg.lead))
    rows = []
    for source, errors in heading_errors(result, true_lead).items():
        rows.append({"world": world_name, "seed": seed, "source": source, **errors.summary()})
    return rows


def _cell(values: list, key: str) -> str:
    numbers = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if key == "steps":
        return f"{statistics.mean(numbers):.0f}" if numbers else "—"
    return mean_std(numbers, 2 if key in ("lag1", "with_turn") else 4 if key != "sum_deg" else 2)


def main() -> None:
    parser = seeded_parser(__doc__)
    parser.add_argument("--long-seeds", type=int, default=3, help=f"seeds of the {LONG}")
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    args = parser.parse_args()
    seeds = {w: args.long_seeds if w == LONG else args.seeds for w in args.worlds}
    jobs = sorted(((w, s) for w in args.worlds for s in range(seeds[w])), key=lambda job: job[0] != LONG)
    rows = rows_of(run, jobs, args.workers)
    table = []
    for world in args.worlds:
        for source in ("panels", "slice ICP", "registration 3D", "solution"):
            sel = [r for r in rows if r["world"] == world and r["source"] == source]
            if sel:
                table.append([world, source, len(sel)] + [_cell([r[k] for r in sel], k) for k in FIGURES])
    results = Results("heading", "Where the heading goes: each step's heading error by source", ABOUT)
    columns = [
        "world",
        "source",
        "seeds",
        "steps",
        "mean (°)",
        "σ (°)",
        "σ assumed (°)",
        "lag-1",
        "with turn",
        "end sum (°)",
    ]
    results.table(columns, table)
    results.note(
        f"Seeds 0–{args.seeds - 1} (the 1 km tube 0–{args.long_seeds - 1}); each seed's figures in the results' data."
    )
    results.data = rows
    results.save()


if __name__ == "__main__":
    main()
