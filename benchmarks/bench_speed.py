"""Where the default 6-DoF graph's mapping time goes, against the slower ways it replaced,
measured in the same run (issue 4's speed target: the 1 km tube in <= 60 s, <= 1.5 GB).

Three rows per recording, each the median of ``--repeats`` runs:
- cycles: the mapper over every cycle, the recording read in a thread (as before) or in a
  child process, the 3D registrations in turn (the streaming mapper) or on the two background
  threads, each sweep's preparation and registration as two tasks (as before) or as one (what
  ``map_recording`` does now);
- graph: the batch optimisation of the same graph by GTSAM's LevenbergMarquardtOptimizer and
  by graph/solver.py (the same algorithm driven from Python, see there why);
- end to end: ``platoon-slam map`` in a subprocess, wall time and peak resident memory.

    python benchmarks/bench_speed.py [--length 1000] [--repeats 3] [--recording FILE]
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Results

ABOUT = """The default method's time on the 1 km tube, against the slower ways it replaced, in the same run:
medians of the repeats, ratios to the row above. Peak memory counts `platoon-slam map` and its reader
process together. Target: ≤ 60 s, ≤ 1.5 GB."""


def _add_as_two_tasks(self, estimate, points_base, seeds, skip=None, alone=False) -> None:
    """The other way to schedule the background registrar, for comparison: a sweep's preparation
    and its registration as separate tasks (the registration waits on the other worker)."""
    from platoon_slam.mapper.registrar import _register_pair
    from platoon_slam.registration.icp3d import Cloud3D

    cloud, previous = self._run(Cloud3D.prepare, points_base, self.cfg, 1), self._prev
    if previous is not None:
        self._pending.append(
            self._run(lambda: _register_pair(estimate, cloud.result(), previous.result(), seeds, self.cfg))
        )
    self._prev = cloud
    while len(self._pending) > self.AHEAD:
        self._pending.popleft().result()


def time_cycles(recording: Path, background: bool, reader: str, two_tasks: bool = False) -> tuple[float, list]:
    from platoon_slam.config import MappingConfig
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import prefetched, read_ahead, read_cycles
    from platoon_slam.mapper import PlatoonMapper

    mapper, cycles = PlatoonMapper(MappingConfig(), background=background), []
    if two_tasks:
        mapper._registrar.add = _add_as_two_tasks.__get__(mapper._registrar)
    started = time.perf_counter()
    if reader == "process":
        for cycle in read_ahead(recording):
            cycles.append(mapper.process(cycle))
    else:
        with Recording(recording) as rec:
            for cycle in prefetched(read_cycles(rec)):
                cycles.append(mapper.process(cycle))
    mapper.finish()
    return time.perf_counter() - started, cycles


def time_graph(cycles: list, ours: bool) -> float:
    import gtsam

    from platoon_slam.config import MappingConfig
    from platoon_slam.graph import platoon_graph3d
    from platoon_slam.graph.solver import levenberg_marquardt

    for c in cycles:
        c.poses.set3(*c.lifted())
    graph, values = platoon_graph3d.build_graph(cycles, MappingConfig().graph)
    started = time.perf_counter()
    if ours:
        levenberg_marquardt(graph, values)
    else:
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(100)
        gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    return time.perf_counter() - started


def time_end_to_end(recording: Path) -> tuple[float, float, float]:
    """Wall seconds of `platoon-slam map` in a fresh process, the mapping time it reports
    (summary.json: reading, cycles, graph and map, without start-up and writing the outputs),
    and the peak of the resident memory of it and its reader process together (sampled every
    0.1 s from /proc; shared pages count twice, so this errs high)."""
    with tempfile.TemporaryDirectory() as out:
        cli = Path(sys.executable).with_name("platoon-slam")
        started = time.perf_counter()
        process = subprocess.Popen(
            [str(cli), "map", str(recording), "--out", out], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        peak = 0.0
        while process.poll() is None:
            peak = max(peak, sum(rss_mb(pid) for pid in process_tree(process.pid)))
            time.sleep(0.1)
        seconds = time.perf_counter() - started
        if process.returncode:
            raise RuntimeError(f"platoon-slam map {recording} failed ({process.returncode})")
        mapping = json.loads((Path(out) / "summary.json").read_text())["seconds_total"]
    return seconds, mapping, peak


def _cycle_count(recording: Path) -> int:
    from platoon_slam.datasets.cycles import read_ahead

    return sum(1 for _ in read_ahead(recording))


def process_tree(pid: int) -> list[int]:
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return [pid]
    return [pid] + [p for child in children for p in process_tree(int(child))]


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--length", type=float, default=1000.0, help="simulated lava tube length (m)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--recording", type=Path, help="map this recording instead of simulating one")
    parser.add_argument("--end-to-end-only", action="store_true", help="only the last rows (platoon-slam map)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the mapper's warnings (a missed panel) are not the subject here
    with tempfile.TemporaryDirectory() as tmp:
        recording = args.recording
        if recording is None:
            from platoon_slam.config import validate
            from platoon_slam.simulation.run import simulate

            recording = Path(tmp) / "tube.mcap"
            simulate(validate({"world": {"type": "lava-tube", "length": args.length}}), recording)
        times: dict[str, list[float]] = {}
        n = _cycle_count(recording)
        for _ in range(args.repeats):
            for name, background, reader, two_tasks in (
                ()
                if args.end_to_end_only
                else (
                    ("cycles: reader thread, registrations in turn", False, "thread", False),
                    ("cycles: reader process, registrations in turn", False, "process", False),
                    (
                        "cycles: reader process, background registrations, two tasks a sweep",
                        True,
                        "process",
                        True,
                    ),
                    (
                        "cycles: reader process, background registrations, one task a sweep",
                        True,
                        "process",
                        False,
                    ),
                )
            ):
                cycles = None  # each pass starts without the last one's cycles in memory
                gc.collect()
                seconds, cycles = time_cycles(recording, background, reader, two_tasks)
                times.setdefault(name, []).append(seconds)
            for name, ours in (
                () if args.end_to_end_only else (("graph, GTSAM's optimizer", False), ("graph, graph/solver.py", True))
            ):
                times.setdefault(name, []).append(time_graph(cycles, ours))
            cycles = None
            gc.collect()
            seconds, mapping, peak_mb = time_end_to_end(recording)
            times.setdefault("`platoon-slam map`: mapping (summary.json)", []).append(mapping)
            times.setdefault("`platoon-slam map`: wall, with start-up and outputs", []).append(seconds)
    rows, previous = [], None
    for name, values in times.items():
        median = statistics.median(values)
        ratio = (
            "" if previous is None or name.startswith(("graph, GTSAM", "`platoon-slam")) else f"{median / previous:.2f}"
        )
        rows.append([name, f"{median:.1f}", f"{1000 * median / n:.0f}", ratio])
        previous = median
    results = Results("speed", "Speed: mapping the 1 km tube", ABOUT)
    results.table(["stage", "seconds (median)", "ms per cycle", "ratio to the row above"], rows)
    source = recording.name if args.recording else f"a simulated {args.length:.0f} m tube"
    results.note(f"{source}: {n} cycles, median of {args.repeats} runs.")
    results.note(f"Peak resident memory of `platoon-slam map` with its reader process (last run): {peak_mb:.0f} MB.")
    results.data = times
    results.save()


if __name__ == "__main__":
    main()
