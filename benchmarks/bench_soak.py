"""A soak run (issue 7): a long simulated tube (2 km by default) mapped with the default graph
method, sampling the mapper's resident memory and its time per cycle as it goes, to show
whether either grows with the distance. Prints a row per tenth of the run.

    python benchmarks/bench_soak.py [--length 2000] [--recording FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
from results import Results

ABOUT = """A 2 km tube mapped with the default method from a recording simulated beforehand: memory may grow
only with the map (a voxel map in blocks), time per cycle must stay flat."""


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def array_bytes(value) -> int:
    """The bytes of the arrays a value holds (through records, dicts, lists and tuples)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if dataclasses.is_dataclass(value):
        return sum(array_bytes(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, dict):
        return sum(array_bytes(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(array_bytes(v) for v in value)
    return 0


def main() -> None:
    from platoon_slam.mapper import cycle as mapper_cycle
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--length", type=float, default=2000.0)
    parser.add_argument("--recording", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        recording = args.recording
        if recording is None:
            recording = Path(tmp) / "tube.mcap"
            started = time.perf_counter()
            simulate(validate({"world": {"type": "lava-tube", "length": args.length}}), recording)
            print(f"simulated {args.length:.0f} m in {time.perf_counter() - started:.0f} s")
        samples = []  # (cycle, lead path so far, seconds this cycle, RSS)
        path = [0.0]
        last = [None]

        def on_cycle(c):
            if last[0] is not None:
                path[0] += float(np.linalg.norm(c.poses.T_world_lead[:2, 2] - last[0]))
            last[0] = c.poses.T_world_lead[:2, 2].copy()
            samples.append((c.index, path[0], c.seconds, rss_mb()))

        made = []  # the mapper's block map, kept to say what its memory holds at the end
        block_map = mapper_cycle.BlockMap
        mapper_cycle.BlockMap = lambda *a, **k: made.append(block_map(*a, **k)) or made[-1]
        started = time.perf_counter()
        result = map_recording(recording, MappingConfig(), on_cycle=on_cycle)
        wall = time.perf_counter() - started
        after = rss_mb()  # after the graph and the final map
    s = np.array(samples)
    results = Results("soak", "Soak: a 2 km tube", ABOUT)
    rows = [
        [k, int(part[-1, 0]) + 1, f"{part[-1, 1]:.0f}", f"{1000 * np.median(part[:, 2]):.0f}", f"{part[-1, 3]:.0f}"]
        for k, part in enumerate(np.array_split(s, 10), start=1)
        if k % 2 == 0
    ]
    columns = ["tenth (every other)", "cycles", "lead path (m)", "ms per cycle (median)", "RSS at its end (MB)"]
    results.table(columns, rows)
    blocks = made[-1].blocks
    points = sum(b.points.nbytes for b in blocks) / 2**20
    slices = sum(s.nbytes for b in blocks for s in b.slices) / 2**20
    per_cycle = array_bytes(result.cycles) / len(result.cycles) / 1024
    results.note(
        f"{len(s)} cycles, {s[-1, 1]:,.0f} m, mapping {wall:.0f} s, {len(result.cloud) / 1e6:.2f} M map points. Memory "
        f"grew {s[-1, 3] - s[0, 3]:.0f} MB: the block map's points {points:.1f} MiB, its slices {slices:.1f} MiB, "
        f"each cycle's estimate {per_cycle:.1f} kB; {after:.0f} MB after the graph and the map."
    )
    results.save()


if __name__ == "__main__":
    main()
