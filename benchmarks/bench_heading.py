"""Where the heading goes (issue 20): each lead step's heading error as every source measured it
(the panels, the slice ICP, the 3D registration) and as the default graph solved it, against
the simulator's truth, over seeds and tube lengths.

    python benchmarks/bench_heading.py [--seeds 5] [--long-seeds 3] [--workers 2] [--worlds "lava tube 32 m" ...]

A random walk of σ per step ends ≈ σ √n off in heading; "lag-1" near 0 (and, in the data,
"with_turn" near 0) say the error is a random walk, not a bias or a scale error of the turns.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from results import Results

from bench_methods import mean_std, rows_of, seeded_parser
from platoon_slam.evaluation.heading_budget import SOURCES

ABOUT = """Each lead step's heading error by source (from the true pose before it), default method, mean ± std over
seeds; "assumed": the σ the graph gives that source."""
WORLDS = {
    "lava tube 32 m": {},
    "open tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}},
    "lava tube 1 km": {"world": {"type": "lava-tube", "length": 1000.0}},
}
LONG = "lava tube 1 km"  # the longest first, so that the workers finish together
LONG_TUBES = ["open tube 200 m", LONG]  # by default: where the walk matters (the 32 m tube on request)
FIGURES = ("sigma_deg", "assumed_sigma_deg", "lag1", "sum_deg")  # the mean (sum / steps), with_turn: in the data
COLUMNS = ["world", "source", "σ (°)", "assumed (°)", "lag-1", "end sum (°)"]
DECIMALS = {"mean_deg": 4, "lag1": 2, "sum_deg": 1}  # else 3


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
    return mean_std([v for v in values if v is not None], DECIMALS.get(key, 3))  # mean_std drops NaN


def table(rows: list[dict], worlds: list[str]) -> list[list]:
    """One row per world and source: the seeds' figures as mean ± std."""
    out = []
    for world in worlds:
        for source in SOURCES:
            sel = [r for r in rows if r["world"] == world and r["source"] == source]
            if sel:
                out.append([world, source] + [_cell([r[k] for r in sel], k) for k in FIGURES])
    return out


def main() -> None:
    parser = seeded_parser(__doc__)
    parser.add_argument("--long-seeds", type=int, default=3, help=f"seeds of the {LONG}")
    parser.add_argument("--worlds", nargs="+", default=LONG_TUBES, choices=list(WORLDS))
    args = parser.parse_args()
    seeds = {w: args.long_seeds if w == LONG else args.seeds for w in args.worlds}
    jobs = sorted(((w, s) for w in args.worlds for s in range(seeds[w])), key=lambda job: job[0] != LONG)
    rows = rows_of(run, jobs, args.workers)
    results = Results("heading", "Heading error per step, by source", ABOUT)
    results.table(COLUMNS, table(rows, args.worlds))
    results.note(
        f"Seeds 0–{args.seeds - 1} (1 km: 0–{args.long_seeds - 1}); per seed, and other worlds run, in the data."
    )
    results.data = rows
    results.save()


if __name__ == "__main__":
    main()
