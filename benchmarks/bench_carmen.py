"""The single-robot 2D mode on the CARMEN benchmark logs (issues 6 and 21): the trajectory against
the logs' corrected poses (a reference SLAM solution, not ground truth), beside the log's own
ODOM poses: ATE after an SE(2) alignment, mean translational RPE over 1 m and 10 m of path, the
loop closures accepted, the time, scans a second and the peak memory of the process that mapped
the log. The odometry is the wheels' alone (the reader leaves out the ODOM lines' re-anchoring to
the reference at every scan, docs/real-data.md), and every log is mapped again with it degraded
(``degraded``: a seeded scale error of 5 % and a heading drift of 2° per metre, and a little
noise), and scored the same way.

    python benchmarks/bench_carmen.py [LOG ...] [--data ../shared/data/carmen] [--workers 2] [--images DIR]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Optional

import numpy as np
from results import Results

ABOUT = """Against each log's corrected poses (a reference solution, not truth): ATE after SE(2)
fit, RPE over 10 m. ODOM: wheels alone (orebro: none); degraded: seeded 5 % scale error,
2°/m heading drift. Revisits: scans ≥ 30 s apart within 1 m and 60° by the reference; the
share of the later's points within 5 cm of the earlier's. False: > 0.5 m or 3° off the reference.
Maps: [seattle](images/carmen_seattle.png), [aces](images/carmen_aces.png)."""

LOGS = [
    "aces",
    "csail",
    "freiburg-079",
    "freiburg-101",
    "freiburg-campus",
    "infinite-corridor",
    "seattle",
    "orebro",
    "belgioioso",
    "fhw",
    "edmonton",
    "acapulco",
]
DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "carmen"
)
SCALE, DRIFT_DEG_PER_M = 0.05, 2.0
# An accepted closure off the reference's relative pose by more than this is counted false (m, degrees):
# well above the reference's own error between two passes, well below a lookalike's (a door, a corridor bay).
FALSE_M, FALSE_DEG = 0.5, 3.0
RESIDUAL_M, RESIDUAL_DEG = 0.2, 1.0  # issue 21: every accepted closure within this of the solution
# Revisit consistency: a SICK LMS's ranges are good to about a centimetre, so two passes of a wall
# placed right lie within a few (the URG-04LX bench gates at 0.1 m for its noisier ranges).
REVISIT_GATE_M = 0.05


def degraded(odometry: list, seed: int) -> list:
    """The odometry with each step's length scaled by 1 ± 5 % and its heading drifting 2°/m (the
    signs drawn from ``seed``), and 1 cm, 0.2° of noise a step: what raw wheels on a new floor give."""
    from platoon_slam.geometry import se2

    rng = np.random.default_rng(seed)
    scale = 1.0 + SCALE * rng.choice([-1.0, 1.0])
    drift = math.radians(DRIFT_DEG_PER_M) * rng.choice([-1.0, 1.0])
    out, pose = [], None
    for before, now in zip([None, *odometry[:-1]], odometry):
        if now is None or before is None:
            pose = None if now is None else (pose if pose is not None else se2.from_xytheta(*now))
            out.append(None if pose is None else se2.to_xytheta(pose))
            continue
        x, y, th = se2.to_xytheta(se2.inverse(se2.from_xytheta(*before)) @ se2.from_xytheta(*now))
        noisy = (scale * x + rng.normal(0, 0.01), scale * y + rng.normal(0, 0.01))
        turn = th + drift * math.hypot(x, y) + rng.normal(0, math.radians(0.2))
        pose = pose @ se2.from_xytheta(*noisy, turn)
        out.append(se2.to_xytheta(pose))
    return out


def _errors(est: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    """ATE, and mean translational RPE over 1 m and 10 m of the reference path (m)."""
    from platoon_slam.evaluation import metrics

    rpe1, rpe10 = (float(np.mean(metrics.rpe_translation(est, ref, d))) for d in (1.0, 10.0))
    return metrics.ate_rmse(est, ref), rpe1, rpe10


def _odometry_errors(odometry: list, ref: np.ndarray) -> Optional[tuple[float, float, float]]:
    """The odometry's errors over the scans that have it; None where fewer than half do (orebro's
    wheel motion is not in the log)."""
    from platoon_slam.geometry import se2, se3

    have = [k for k, p in enumerate(odometry) if p is not None]
    if len(have) < len(odometry) / 2:
        return None
    return _errors(se3.from_se2(np.array([se2.from_xytheta(*odometry[k]) for k in have])), ref[have])


def closure_checks(closures: list, poses: np.ndarray, reference: np.ndarray, scans: list) -> dict:
    """The accepted closures (graph.closures2d.Closure) as relations (metrics.relation_errors)
    against the reference, ``false`` where off it by more than FALSE_M or FALSE_DEG, ``scans_back``
    those of them whose later scan fits the earlier's place better at the closure's pose than at the
    reference's (where the reference is the one off), and against the solved ``poses`` (SE(2)):
    how many are off them by more than RESIDUAL_M or RESIDUAL_DEG, and the largest offsets (m, degrees)."""
    from platoon_slam.evaluation import metrics
    from platoon_slam.geometry import se3

    accepted = [c for c in closures if c.accepted]
    if not accepted:
        return {"false": 0, "scans_back": 0, "residual_over": 0, "residual_max": [0.0, 0.0]}
    first, second = (np.array([getattr(c, end) for c in accepted]) for end in ("earlier", "later"))
    relative = se3.from_se2(np.array([c.T for c in accepted]))

    def off(trajectory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return metrics.relation_errors(np.arange(len(trajectory)), se3.from_se2(trajectory), first, second, relative)

    (wrong_m, wrong_deg), (residual_m, residual_deg) = off(reference), off(poses)
    false = np.nonzero((wrong_m > FALSE_M) | (wrong_deg > FALSE_DEG))[0]
    return {
        "false": len(false),
        "scans_back": sum(_fits_better(scans, reference, accepted[i]) for i in false),
        "residual_over": int(np.sum((residual_m > RESIDUAL_M) | (residual_deg > RESIDUAL_DEG))),
        "residual_max": [float(residual_m.max()), float(residual_deg.max())],
    }


def _fits_better(scans: list, reference: np.ndarray, closure, around: int = 10) -> bool:
    """Whether the closure's later scan lands on the earlier scan's place (the scans ``around`` it,
    placed by the reference) with more points within REVISIT_GATE_M at the closure's relative pose
    than at the reference's."""
    from scipy.spatial import cKDTree

    from platoon_slam.geometry import se2

    j, k = closure.earlier, closure.later
    home = se2.inverse(reference[j])
    near = range(max(0, j - around), min(len(scans), j + around + 1))
    place = cKDTree(np.vstack([se2.transform_points(home @ reference[i], scans[i]) for i in near]))

    def share(T: np.ndarray) -> float:
        d, _ = place.query(se2.transform_points(T, scans[k]), distance_upper_bound=REVISIT_GATE_M)
        return float(np.isfinite(d).mean())

    return share(closure.T) > share(home @ reference[k])


def run(job) -> dict:
    """One log mapped from its ODOM, or from its ODOM degraded: the figures and the run's cost."""
    path, degrade, images = job
    from platoon_slam.config import ScanMappingConfig
    from platoon_slam.mapping.scan_consistency import consistency, revisit_pairs
    from platoon_slam.geometry import se2, se3
    from platoon_slam.modes.single_robot import map_scans, read_log

    cfg = ScanMappingConfig()
    scan_log = read_log(path, cfg)
    odometry = degraded(scan_log.odometry, seed=len(scan_log.scans)) if degrade else scan_log.odometry
    reference = np.array([se2.from_xytheta(*p) for p in scan_log.reference])
    ref = se3.from_se2(reference)
    pairs = revisit_pairs(reference, scan_log.stamps * 1e-9)
    started = time.perf_counter()
    result = map_scans(scan_log.scans, odometry, scan_log.stamps, cfg)
    seconds = time.perf_counter() - started
    if images and not degrade:
        from platoon_slam.outputs.figures import scan_maps

        name = Path(path).name.split("-corrected")[0]
        maps = {"the log's corrected poses": reference, "ours": result.poses}
        scan_maps(Path(images) / f"carmen_{name}", name, scan_log.scans, maps)
    return {
        "scans": len(scan_log.scans),
        "odometry": _odometry_errors(odometry, ref),
        "ours": _errors(se3.from_se2(result.poses), ref),
        "accepted": sum(c.accepted for c in result.closures),
        "candidates": len(result.closures),
        "closure_checks": closure_checks(result.closures, result.poses, reference, scan_log.scans),
        # the pairs found by the reference's poses, scored at the reference's and at ours
        "revisits": {
            "pairs": len(pairs),
            "reference": consistency(scan_log.scans, reference, pairs, REVISIT_GATE_M),
            "ours": consistency(scan_log.scans, result.poses, pairs, REVISIT_GATE_M),
        },
        "seconds": seconds,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="*", default=LOGS)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--images", type=Path, help="write each log's map beside the map at its corrected poses here")
    args = parser.parse_args()
    jobs = [
        (args.data / f"{name}-corrected.log.gz", degrade, args.images)
        for degrade in (False, True)
        for name in args.logs
    ]
    with ProcessPoolExecutor(args.workers, max_tasks_per_child=1) as pool:
        done = list(pool.map(run, jobs))
    data = []
    for (path, degrade, _), figures in zip(jobs, done):
        data.append({"log": path.name.split("-corrected")[0], "degraded": degrade, **figures})
        print(data[-1], file=sys.stderr, flush=True)
    results = Results("carmen", "Real 2D logs in the single-robot mode (CARMEN)", ABOUT)
    results.table(COLUMNS, rows_of(data))
    for note in notes_of(data):
        results.note(note)
    results.data = data
    results.save()


COLUMNS = [
    "log (scans)",
    "ATE (m), ODOM / ours",
    "degraded ODOM: ours",
    "RPE 10 m (m), ODOM / ours",
    "revisits ≤ 5 cm, ref / ours",
    "closures (false), scans/s, peak MB",
]


def rows_of(data: list[dict]) -> list[list[str]]:
    """A row per log: its ATE from the ODOM and from the degraded ODOM, its RPE, revisits and cost."""
    rows = []
    for run in (d for d in data if not d["degraded"]):
        worse = next(d for d in data if d["degraded"] and d["log"] == run["log"])
        rate = run["scans"] / run["seconds"]
        rows.append(
            [
                f"{run['log']} ({run['scans']})",
                f"{_figure(run['odometry'], 0, '.2f')} / {run['ours'][0]:.3f}",
                f"{worse['ours'][0]:.3f}",
                f"{_figure(run['odometry'], 2, '.3f')} / {run['ours'][2]:.3f}",
                _revisit_cell(run["revisits"]),
                f"{run['accepted']}/{run['candidates']} ({run['closure_checks']['false']}), {rate:.0f}, "
                f"{run['peak_mb']:.0f}",
            ]
        )
    return rows


def _revisit_cell(revisits: dict) -> str:
    if not revisits["pairs"]:
        return "—"
    return f"{revisits['reference']:.0%} / {revisits['ours']:.0%}"


def _figure(errors: Optional[tuple], at: int, spec: str) -> str:
    return "—" if errors is None else format(errors[at], spec)


def notes_of(data: list[dict]) -> list[str]:
    medians, rates, checks = [], [], []
    for degrade in (False, True):
        runs = [d for d in data if d["degraded"] == degrade]
        medians.append(statistics.median(d["ours"][0] for d in runs))
        rates.append(sum(d["scans"] for d in runs) / sum(d["seconds"] for d in runs))
        checks.append([d["closure_checks"] for d in runs])
    false, back, over = (
        [sum(c[key] for c in runs) for runs in checks] for key in ("false", "scans_back", "residual_over")
    )
    revisited = [d["revisits"] for d in data if not d["degraded"] and d["revisits"]["pairs"]]
    held = sum(r["ours"] >= r["reference"] for r in revisited)
    return [
        f"Median ATE {medians[0]:.3f} m, degraded {medians[1]:.3f} m; "
        f"{rates[0]:.1f} and {rates[1]:.1f} scans a second.",
        f"False closures {false[0]}, degraded {false[1]}; of them fitting the scans better than the reference: "
        f"{back[0]}, {back[1]}; "
        f"off the solution by > {RESIDUAL_M} m or {RESIDUAL_DEG:.0f}°: {over[0]}, {over[1]}.",
        f"Revisits: ours at least as consistent as the reference on {held} of {len(revisited)} logs.",
    ]


if __name__ == "__main__":
    main()
