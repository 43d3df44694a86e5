"""Long open tubes, where nothing closes a loop (issues 4 and 20):

- a 100 m straight, nearly featureless section (110 m tube, walls smoothed to 5 % of their
  roughness): no collapse along the axis (tube length error < 1 %), and the graph's reported
  covariance of the end position covers the true error (NEES over the seeds);
- a 200 m meandering tube: error growth in mm per metre travelled (issue 20: <= 3 mm/m; the
  paper's 20 mm/m);
- a 1 km tube (issue 20: end error <= 5 m, NEES in its band);
- two tubes made outside the project's generators (a smooth 60 m and a rough 250 m, a new one
  per seed), where no setting was tuned.

    python benchmarks/bench_long_runs.py [--seeds 5] [--long-seeds 3] [--workers 2] [--worlds ...]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from results import REPO, Results
from scipy.stats import chi2

from bench_methods import mean_std, rows_of, seeded_parser

ABOUT = """No loop to close: a straight, smooth 100 m (length vs the same scans at true poses), a
meandering 200 m (≤ 3 mm/m; the paper's 20), 1 km (≤ 5 m), tubes made elsewhere. Mean ± std, lead."""

WORLDS = {
    "featureless 100 m": {
        "world": {"type": "lava-tube", "length": 110.0, "featureless": {"start": 5.0, "length": 100.0}}
    },
    "open tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}},
    "lava tube 1 km": {"world": {"type": "lava-tube", "length": 1000.0}},
}
# Tubes made outside the project's generators (tests/outside_meshes.py: a random floor line and
# sections swept by trimesh, a flat sandy floor), a new one for each seed: (length m, wall roughness m).
OUTSIDE = {"outside, smooth 60 m": (60.0, 0.0), "outside, rough 250 m": (250.0, 0.05)}
LONG = "lava tube 1 km"  # fewer seeds (--long-seeds), started first so that the workers finish together
METHODS = {
    "platoon-icp": {"method": "platoon-icp"},
    "graph 3-DoF": {"method": "graph", "graph": {"dof": 3}},
    "graph 6-DoF": {"method": "graph"},
}


def _world(name: str, seed: int, tmp: Path) -> dict:
    """The simulation's world section; an outside tube's mesh is written to ``tmp``."""
    if name not in OUTSIDE:
        return WORLDS[name]
    sys.path.insert(0, str(REPO / "tests"))
    from outside_meshes import random_tube

    length, roughness = OUTSIDE[name]
    path = tmp / "tube.ply"
    random_tube(length, seed, roughness).export(path)
    return {"world": {"type": "mesh", "path": str(path), "floor_material": "sand"}}


def run(args) -> list[dict]:
    world_name, seed = args
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.evaluation.report import evaluate
    from platoon_slam.outputs.platoon import write_outputs
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "run.mcap"
        simulate(validate({"seed": seed, **_world(world_name, seed, Path(tmp))}), bag)
        for name in _methods(world_name):
            t = time.perf_counter()
            try:
                result = map_recording(bag, MappingConfig.model_validate(METHODS[name]))
            except Exception as err:  # reported, not fatal to the table
                print(f"{name} failed on {world_name} seed {seed}: {err}")
                continue
            seconds = time.perf_counter() - t
            out = Path(tmp) / name.replace(" ", "_")
            write_outputs(result, out, overwrite=True)
            report = evaluate(bag, out)
            lead, length = report["lead"], report["tube_length"]
            rows.append(
                {
                    "world": world_name,
                    "seed": seed,
                    "method": name,
                    "seconds": seconds,
                    "end_error_m": lead["end_error_m"],
                    "path_m": lead["true_path_m"],
                    "growth_mm_per_m": 1000 * lead["end_error_m"] / lead["true_path_m"],
                    "length_error_percent": 100 * length["error_vs_reference_m"] / length["reference_m"],
                    "nees": lead.get("end_nees", float("nan")),
                    "nees_dof": lead.get("end_nees_dof", 0),
                    "fitted_median_m": report["map_fitted"]["median_m"],
                }
            )
    return rows


COLUMNS = ["world", "method", "end error (m)", "growth (mm/m)", "length error (%)", "end NEES (dof)", "its 95 % band"]
COLUMNS += ["fitted map median (cm)", "map time (s)"]
ALL_METHODS = ("featureless 100 m", "open tube 200 m")  # issue 4's worlds: every method mapped
SHOWN = ("platoon-icp", "graph 6-DoF")  # elsewhere: the paper's method and the default
BRIEF = "elsewhere the paper's method and the default only"


def _methods(world: str):
    return METHODS if world in ALL_METHODS else SHOWN


def table(rows: list[dict], worlds: list[str]) -> list[list[str]]:
    """One row per world and method: mean ± std over the seeds; the NEES against its χ² band."""
    out = []
    for world in worlds:
        for method in _methods(world):
            sel = [r for r in rows if r["world"] == world and r["method"] == method]
            if not sel:
                continue
            dof, n = sel[0]["nees_dof"], len(sel)
            band = f"{chi2.ppf(0.025, n * dof) / n:.2f} – {chi2.ppf(0.975, n * dof) / n:.2f}" if dof else "—"
            nees = f"{statistics.mean(r['nees'] for r in sel):.2f} ({dof})" if dof else "—"
            figures = [
                mean_std([r[k] for r in sel]) for k in ("end_error_m", "growth_mm_per_m", "length_error_percent")
            ]
            median = mean_std([100 * r["fitted_median_m"] for r in sel], 1)
            out.append([world, method, *figures, nees, band, median, mean_std([r["seconds"] for r in sel], 1)])
    return out


def main() -> None:
    parser = seeded_parser(__doc__)
    parser.add_argument("--long-seeds", type=int, default=3, help=f"seeds of the {LONG}")
    parser.add_argument("--worlds", nargs="+", default=[*WORLDS, *OUTSIDE], choices=[*WORLDS, *OUTSIDE])
    args = parser.parse_args()
    seeds = {w: args.long_seeds if w == LONG else args.seeds for w in args.worlds}
    jobs = sorted(((w, s) for w in args.worlds for s in range(seeds[w])), key=lambda job: job[0] != LONG)
    rows = rows_of(run, jobs, args.workers)
    results = Results("long_runs", "Long open tubes: error growth and covariance consistency", ABOUT)
    results.table(COLUMNS, table(rows, args.worlds))
    results.note(f"Seeds 0–{args.seeds - 1} (1 km: 0–{args.long_seeds - 1}); {BRIEF}.")
    results.data = rows
    results.save()


if __name__ == "__main__":
    main()
