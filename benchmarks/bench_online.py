"""The online form on a long tube (issue 7): the 6-DoF graph kept current by iSAM2 one
platoon cycle at a time, with a caller's thread taking snapshots (map + poses) all along.
Prints the per-cycle latency (median, 95th and 99th percentile, worst; first and last tenth),
the snapshots' time and size, and peak memory.

    python benchmarks/bench_online.py [--recording FILE | --length 1000] [--snapshot-every 5]
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from results import Results

ABOUT = """The 6-DoF graph kept current cycle by cycle (a fixed-lag smoother over `graph.online_window`
cycles) while another thread takes snapshots: the latency must stay bounded and flat."""


def main() -> None:
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.mapper import PlatoonMapper
    from platoon_slam.simulation.run import simulate

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recording", type=Path)
    parser.add_argument("--length", type=float, default=1000.0)
    parser.add_argument("--snapshot-every", type=float, default=5.0, help="seconds between the watcher's snapshots")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        recording = args.recording
        if recording is None:
            recording = Path(tmp) / "tube.mcap"
            simulate(validate({"world": {"type": "lava-tube", "length": args.length}}), recording)
        mapper = PlatoonMapper(MappingConfig(), online=True)
        latency, snaps, done = [], [], threading.Event()

        def watch():
            while not done.wait(args.snapshot_every):
                started = time.perf_counter()
                snap = mapper.snapshot()
                snaps.append((time.perf_counter() - started, len(snap.lead), len(snap.cloud)))

        watcher = threading.Thread(target=watch, daemon=True)
        started = time.perf_counter()
        with Recording(recording) as rec:
            watcher.start()
            for cycle in read_cycles(rec):
                if not cycle.sweep:
                    continue
                t = time.perf_counter()
                mapper.process(cycle)
                latency.append(time.perf_counter() - t)
        done.set()
        watcher.join()
        wall = time.perf_counter() - started
    ms = 1000 * np.array(latency)
    tenth = max(10, len(ms) // 10)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    closures = mapper.online.closures
    results = Results("online", "The online form on the 1 km tube", ABOUT)
    columns = ["per-cycle latency (ms)", "median", "95 %", "99 %", "worst", "first tenth median", "last tenth median"]
    row = [
        np.median(ms),
        np.percentile(ms, 95),
        np.percentile(ms, 99),
        ms.max(),
        np.median(ms[:tenth]),
        np.median(ms[-tenth:]),
    ]
    results.table(columns, [["`process(cycle)`", *(f"{v:,.0f}" for v in row)]])
    accepted = sum(c.accepted for c in closures)
    results.note(f"{len(ms)} cycles in {wall:.0f} s, loop closures {accepted} of {len(closures)}, peak {peak:.0f} MB.")
    if snaps:
        s = np.array(snaps)
        results.note(
            f"{len(s)} snapshots from another thread: {1000 * np.median(s[:, 0]):.0f} ms median, "
            f"{1000 * s[:, 0].max():.0f} ms worst; the last {int(s[-1, 1])} cycles, {int(s[-1, 2]):,} map points."
        )
    results.save()


if __name__ == "__main__":
    main()
