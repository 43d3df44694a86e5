"""Simulator benchmark: ray-casting throughput and the wall time / memory of whole runs.

    python benchmarks/bench_simulation.py [--repeats 3] [--skip-long]

Each scenario runs in a fresh subprocess (so peak memory is its own) `--repeats` times;
the table shows medians. The ray-casting baseline is trimesh's pure-numpy intersector on the
same mesh and rays, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Results

ABOUT = """Each scenario in its own subprocess (its own peak memory), medians of the repeats, the 1 km tube
once; the ray-casting baseline is trimesh's numpy intersector on the same rays. Targets: the
hallway in < 30 s, 1 km in < 10 min and < 2 GB."""
TARGETS = {"hallway (85 scans)": (30.0, None), "lava tube 1 km": (600.0, 2000.0)}
SCENARIOS = {
    "hallway (85 scans)": {"world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}},
    "lava tube 32 m (37 scans)": {},
    "lava tube 1 km": {"world": {"type": "lava-tube", "length": 1000.0}},
}


def _child_run(name: str) -> None:
    """In a subprocess: generate the world, simulate, print timings and peak RSS as JSON."""
    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate
    from platoon_slam.simulation.worlds import build_world

    cfg = validate(SCENARIOS[name])
    t0 = time.perf_counter()
    world = build_world(cfg.world, cfg.world_seed)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        result = simulate(cfg, Path(tmp) / "run.mcap", world=world)
        size = (Path(tmp) / "run.mcap").stat().st_size
    t2 = time.perf_counter()
    print(
        json.dumps(
            {
                "world_s": t1 - t0,
                "simulate_s": t2 - t1,
                "scans": result.cycles,
                "messages": sum(result.messages.values()),
                "bag_mb": size / 1e6,
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            }
        )
    )


def _child_rays() -> None:
    import numpy as np
    from trimesh.ray.ray_triangle import RayMeshIntersector

    from platoon_slam.config import LavaTubeWorld
    from platoon_slam.simulation.raycast import RayCaster
    from platoon_slam.simulation.worlds.lava_tube import generate

    world = generate(LavaTubeWorld(), seed=0)
    rng = np.random.default_rng(0)

    def rays(n):
        idx = rng.integers(10, len(world.centreline) - 10, n)
        d = rng.normal(size=(n, 3))
        return world.centreline[idx] + [0, 0, 0.3], d / np.linalg.norm(d, axis=1, keepdims=True)

    o, d = rays(200_000)
    caster = RayCaster(world.mesh)
    caster.distances(o[:1000], d[:1000])
    t = time.perf_counter()
    caster.distances(o, d)
    ours = len(o) / (time.perf_counter() - t)
    ob, db = rays(2_000)
    base = RayMeshIntersector(world.mesh)
    t = time.perf_counter()
    base.intersects_first(ob, db)
    baseline = len(ob) / (time.perf_counter() - t)
    print(json.dumps({"embree_rays_per_s": ours, "trimesh_numpy_rays_per_s": baseline, "faces": len(world.mesh.faces)}))


def _spawn(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-long", action="store_true", help="Skip the 1 km tube.")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child == "rays":
        return _child_rays()
    if args.child:
        return _child_run(args.child)

    results = Results("simulation", "Simulator: ray casting and whole runs", ABOUT)
    rays = [_spawn(["--child", "rays"]) for _ in range(args.repeats)]
    ours = statistics.median(r["embree_rays_per_s"] for r in rays)
    base = statistics.median(r["trimesh_numpy_rays_per_s"] for r in rays)
    results.table(
        [f"ray caster (default 32 m tube, {rays[0]['faces']:,} triangles)", "rays/s", "ratio"],
        [
            ["platoon-slam `RayCaster` (Embree 4)", f"{ours:,.0f}", f"{ours / base:.0f}×"],
            ["trimesh `ray_triangle` (numpy baseline)", f"{base:,.0f}", "1×"],
        ],
    )
    rows = []
    for name in SCENARIOS:
        if args.skip_long and "1 km" in name:
            continue
        repeats = 1 if "1 km" in name else args.repeats
        runs = [_spawn(["--child", name]) for _ in range(repeats)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        rows.append(
            [
                name,
                f"{med['scans']:.0f}",
                f"{med['world_s']:.2f}",
                f"{med['simulate_s']:.1f}",
                f"{med['messages']:,.0f}",
                f"{med['bag_mb']:.0f}",
                f"{med['peak_rss_mb']:.0f}",
                _verdict(name, med),
            ]
        )
    columns = ["scenario", "lead scans", "world (s)", "simulate (s)", "messages", "bag (MB)", "peak RSS (MB)", "target"]
    results.table(columns, rows)
    results.save()


def _verdict(name: str, med: dict) -> str:
    if name not in TARGETS:
        return "—"
    seconds, megabytes = TARGETS[name]
    met = med["simulate_s"] < seconds and (megabytes is None or med["peak_rss_mb"] < megabytes)
    limits = f"< {seconds:.0f} s" + (f", < {megabytes / 1000:.0f} GB" if megabytes else "")
    return f"{limits} {'✔' if met else '✘'}"


if __name__ == "__main__":
    main()
