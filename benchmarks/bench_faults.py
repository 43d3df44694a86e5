"""Fault injection (issue 7): the hallway loop and a 200 m tube, each seed mapped clean and
with the issue's mix of faults put into the same recording (10 % of cycles with the panel
blinded, 5 % with corrupted sweep scans, 2 slip bursts of 3 cycles, 2 false loop-closure
candidates proposed to the mapper; simulation/faults.py). The default 6-DoF graph's end error
clean and faulty, per seed and the ratio of the means (target: the faulty within +25 %), and
how many false candidates (truly more than 3 m apart) were accepted. ``--mix others`` puts in
the faults the issue lists outside its mix instead (false panel detections, dropped scans, a
stuck tilt servo, IMU spikes, a stuck IMU; 5 % of the cycles each).

    python benchmarks/bench_faults.py [--seeds 5] [--workers 2] [--mix issue|others]
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

import numpy as np
from bench_methods import mean_std, rows_of, seeded_parser
from results import Results

ABOUT = {
    "issue": """The hallway and a 200 m tube per seed, clean and with faults: 10 % of the cycles with the panel
blinded, 5 % with corrupted sweeps, 2 slip bursts, 2 false closure candidates. Target: the faulty mean
end error within +25 % of the clean one, no false closure accepted.""",
    "others": """As above with the other faults, 5 % of the cycles each: false panels (stale scans), scans
lost from sweeps, a stuck tilt servo, IMU spikes, a stuck IMU.""",
}

WORLDS = {"hallway": {"world": {"type": "hallway"}}, "tube 200 m": {"world": {"type": "lava-tube", "length": 200.0}}}
NOTHING = {"panel_dropout": 0.0, "corrupt_scan": 0.0, "slip_bursts": 0}  # FaultPlan's defaults off
MIXES = {
    "issue": {"panel_dropout": 0.10, "corrupt_scan": 0.05, "slip_bursts": 2, "false_closures": 2},
    "others": {
        **NOTHING,
        "false_panel": 0.05,
        "dropped_scans": 0.05,
        "stuck_servo": 0.05,
        "imu_spike": 0.05,
        "stuck_imu": 0.05,
    },
}
FALSE_APART_M = 3.0  # a proposed pair truly this far apart is a false candidate


def run(args) -> list[dict]:
    world_name, seed, mix = args
    from platoon_slam.config import GraphConfig, LoopClosureConfig, MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.evaluation.report import associate, evaluate, ground_truth_poses
    from platoon_slam.outputs.platoon import write_outputs
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.faults import FaultPlan, inject
    from platoon_slam.simulation.run import simulate

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        clean, faulty = Path(tmp) / "clean.mcap", Path(tmp) / "faulty.mcap"
        simulate(validate({"seed": seed, **WORLDS[world_name]}), clean)
        where = inject(clean, faulty, FaultPlan(seed=seed, **MIXES[mix]))
        with Recording(clean) as rec:
            truth = ground_truth_poses(rec, "lead")
        for label, bag in (("clean", clean), ("faulty", faulty)):
            out = Path(tmp) / label
            proposed = [tuple(pair) for pair in where["false_closure"]] if label == "faulty" else []
            result = map_recording(bag, MappingConfig(graph=GraphConfig(loop=LoopClosureConfig(candidates=proposed))))
            write_outputs(result, out, overwrite=True)
            lead = evaluate(clean, out)["lead"]  # ground truth from the clean copy (the same)
            at = associate(np.array([c.stamp for c in result.cycles]), *truth)[:, :3, 3]
            false = [
                lc
                for lc in result.loop_closures
                if lc.reason.startswith("proposed") and np.linalg.norm(at[lc.earlier] - at[lc.later]) > FALSE_APART_M
            ]
            missing = sorted(c.index for c in result.cycles if c.measured.T_F_L_1 is None and c.index > 0)
            rows.append(
                {
                    "world": world_name,
                    "seed": seed,
                    "run": label,
                    "end_error_m": lead["end_error_m"],
                    "path_m": lead["true_path_m"],
                    "no_step1_panel": len(missing),
                    "faults": sum(len(v) for v in where.values()) if label == "faulty" else 0,
                    "false_closures": len(false),
                    "false_accepted": sum(lc.accepted for lc in false),
                }
            )
    return rows


def main() -> None:
    parser = seeded_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--mix", choices=sorted(MIXES), default="issue")
    args = parser.parse_args()
    jobs = [(w, s, args.mix) for w in WORLDS for s in range(args.seeds)]
    rows = rows_of(run, jobs, args.workers)
    table = []
    for w in WORLDS:
        clean, faulty = ([r for r in rows if r["world"] == w and r["run"] == run] for run in ("clean", "faulty"))
        ratio = statistics.mean(r["end_error_m"] for r in faulty) / statistics.mean(r["end_error_m"] for r in clean)
        table.append(
            [
                w,
                mean_std([r["end_error_m"] for r in clean]),
                mean_std([r["end_error_m"] for r in faulty]),
                f"× {ratio:.2f} {'✔' if ratio <= 1.25 else '✘'}",
                f"{sum(r['false_accepted'] for r in faulty)} of {sum(r['false_closures'] for r in faulty)}",
            ]
        )
    name, title = (
        ("faults", "Fault injection: issue 7's mix")
        if args.mix == "issue"
        else ("faults_others", "Fault injection: the other faults")
    )
    results = Results(name, title, ABOUT[args.mix])
    columns = [
        "world",
        "clean end error (m)",
        "faulty",
        "faulty / clean (≤ 1.25)",
        "false closures accepted",
    ]
    results.table(columns, table)
    results.note(f"Seeds 0–{args.seeds - 1}; mean ± std; every seed's run in the results' data.")
    results.data = rows
    results.save()


if __name__ == "__main__":
    main()
