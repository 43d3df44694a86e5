"""Recording compression: bag size, simulate time and map time with zstd chunks (the default)
against plain chunks, on the same world and seed.

    python benchmarks/bench_compression.py [--repeats 3] [--skip-long]

Each run is a fresh subprocess; the table shows medians over the repeats (the 1 km tube runs
once), and the ratios of the two compressions measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Results

ABOUT = """The same world and seed simulated and mapped with zstd chunks (the default) and plain ones,
interleaved; medians of the repeats, the 1 km tube once. "zstd / none": the ratios."""
SCENARIOS = {
    "lava tube 32 m (default)": {},
    "hallway loop (85 scans)": {"world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}},
    "lava tube 1 km": {"world": {"type": "lava-tube", "length": 1000.0}},
}
COMPRESSIONS = ("zstd", "none")


def _child(name: str, compression: str) -> None:
    """In a subprocess: simulate and map once, print the size and the two times as JSON."""
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate
    from platoon_slam.simulation.worlds import build_world

    cfg = validate(SCENARIOS[name])
    world = build_world(cfg.world, cfg.world_seed)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "run.mcap"
        t0 = time.perf_counter()
        simulate(cfg, bag, world=world, compression=compression)
        t1 = time.perf_counter()
        map_recording(bag, MappingConfig())
        t2 = time.perf_counter()
        size = bag.stat().st_size
    print(json.dumps({"bag_mb": size / 1e6, "simulate_s": t1 - t0, "map_s": t2 - t1}))


def _spawn(name: str, compression: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", name, compression], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-long", action="store_true", help="Skip the 1 km tube.")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return _child(*args.child)

    rows = []
    for name in SCENARIOS:
        if args.skip_long and "1 km" in name:
            continue
        repeats = 1 if "1 km" in name else args.repeats
        runs: dict[str, list[dict]] = {c: [] for c in COMPRESSIONS}
        for _ in range(repeats):  # interleaved, so a slow spell on the machine hits both
            for c in COMPRESSIONS:
                runs[c].append(_spawn(name, c))
        med = {c: {k: statistics.median(r[k] for r in runs[c]) for k in runs[c][0]} for c in COMPRESSIONS}
        for c in COMPRESSIONS:
            m = med[c]
            rows.append([name, c, f"{m['bag_mb']:.1f}", f"{m['simulate_s']:.1f}", f"{m['map_s']:.1f}"])
        z, n = med["zstd"], med["none"]
        rows.append(
            [
                "",
                "**zstd / none**",
                f"**{z['bag_mb'] / n['bag_mb']:.2f}**",
                f"{z['simulate_s'] / n['simulate_s']:.2f}",
                f"{z['map_s'] / n['map_s']:.2f}",
            ]
        )
    results = Results("compression", "Recording compression", ABOUT)
    results.table(["scenario", "chunks", "bag (MB)", "simulate (s)", "map (s)"], rows)
    results.save()


if __name__ == "__main__":
    main()
