"""The refactoring guard: every output of every mode, byte for byte, against a stored list.

    python benchmarks/golden.py --write     # at the commit before a refactor: store the hashes
    python benchmarks/golden.py             # after each step: the same bytes, or what differs

It simulates and maps a fixed set of recordings and logs — the hallway, the 32 m tube, a sloping
tube, a faulty recording, a CARMEN log, a URG-04LX log, hannover1's first scans, 2D and 3D g2o
graphs and MR.CLAM — with every method, runs mesh, export, view and evaluate on a map of each
kind, and hashes (sha256) every file written. summary.json is hashed without its timings (the
keys ``seconds_total``, ``seconds_by_stage`` and ``seconds_per_cycle_*``), LAS/LAZ files without the
day they were written. Embree, BLAS and GTSAM
may round differently on another CPU, so the list is compared on the machine that wrote it
(its header names the machine and commit), and in the same work folder (outputs name their
inputs' paths: manifest.json, evaluation.json). The data come from ../shared/data (or
$PLATOON_SLAM_SHARED_DATA); cases whose data are missing are skipped, and said to be.
Exit status 1 when anything differs. About 15 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
STORED = HERE / "golden.sha256"
WORK = Path(tempfile.gettempdir()) / "platoon-golden"  # fixed: the outputs hold their inputs' paths
MARKER = ".golden-work"  # a work folder this script made (and may empty)
DATA = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", HERE.parents[1] / "shared" / "data"))
METHODS = ("odometry", "platoon", "platoon-icp", "graph")
TIMINGS = ("seconds_total", "seconds_by_stage", "seconds_per_cycle_")
SLOPED = {"world": {"type": "lava-tube", "length": 40, "slope_deg": 12, "floor_elevation_change": 1.5}}
FAULTS = {
    "panel_dropout": 0.10,
    "corrupt_scan": 0.05,
    "slip_bursts": 2,
    "false_panel": 0.05,
    "dropped_scans": 0.05,
    "stuck_servo": 0.05,
    "imu_spike": 0.05,
    "stuck_imu": 0.05,
    "seed": 1,
}


def cli(*args) -> None:
    """One platoon-slam command, as a user runs it (a fresh interpreter each time)."""
    done = subprocess.run(
        [sys.executable, "-m", "platoon_slam.cli", "-q", *map(str, args)], capture_output=True, text=True
    )
    if done.returncode != 0:
        raise SystemExit(f"golden: `platoon-slam {' '.join(map(str, args))}` failed:\n{done.stderr}")


def inspect_all(recording: Path | None, folder: Path, evaluate: bool = True) -> None:
    """What users run on a map folder after `map`."""
    cli("mesh", folder, *(["--voxel", "0.25"] if "hannover" in folder.name else []))
    cli("export", folder)
    cli("view", folder, "--points", "200000")
    if evaluate and recording is not None:
        cli("evaluate", recording, folder)


def platoon_cases(work: Path) -> None:
    runs = {"hallway": ["simulate", "hallway", "--lead-step", str(79.64 / 84)], "tube32": ["simulate", "lava-tube"]}
    for name, command in runs.items():
        bag = work / name / f"{name}.mcap"
        bag.parent.mkdir(parents=True)
        cli(*command, "--out", bag)
        for method in METHODS:
            cli("map", bag, "--method", method, "--out", work / name / method)
    inspect_all(work / "tube32" / "tube32.mcap", work / "tube32" / "graph")
    cli("evaluate", work / "hallway" / "hallway.mcap", work / "hallway" / "graph")

    (work / "sloped").mkdir()
    config = work / "sloped" / "sloped.yaml"
    config.write_text(json.dumps(SLOPED))  # YAML is a superset of JSON
    cli("simulate", "lava-tube", "--config", config, "--out", work / "sloped" / "sloped.mcap")
    for method in ("platoon-icp", "graph"):
        cli("map", work / "sloped" / "sloped.mcap", "--method", method, "--out", work / "sloped" / method)

    from platoon_slam.simulation.faults import FaultPlan, inject

    (work / "faulty").mkdir()
    clean, faulty = work / "faulty" / "clean.mcap", work / "faulty" / "faulty.mcap"
    cli("simulate", "lava-tube", "--seed", "1", "--out", clean)
    (work / "faulty" / "injected.json").write_text(
        json.dumps(inject(clean, faulty, FaultPlan(**FAULTS)), sort_keys=True) + "\n"
    )
    for method in ("platoon-icp", "graph"):
        cli("map", faulty, "--method", method, "--out", work / "faulty" / method)


def real_cases(work: Path) -> list[str]:
    """The real data sets present; returns the names skipped."""
    skipped = []
    logs = {"carmen": DATA / "carmen" / "orebro-corrected.log.gz", "urg04lx": DATA / "urg04lx" / "exp2.dat"}
    for name, log in logs.items():
        if not log.is_file():
            skipped.append(f"{name} ({log} not found)")
            continue
        cli("map", log, "--out", work / name)
        inspect_all(log if name == "carmen" else None, work / name)

    hannover = DATA / "scans3d" / "hannover1"
    if (hannover / "scan007.pose").is_file():
        scans = work / "hannover_scans"
        scans.mkdir()
        for k in range(8):
            for suffix in (".asc.gz", ".pose"):
                shutil.copy(hannover / f"scan{k:03d}{suffix}", scans)
        cli("map", scans, "--out", work / "hannover")
        inspect_all(None, work / "hannover")
    else:
        skipped.append(f"hannover1 ({hannover} not found)")

    graphs = DATA / "g2o"
    for name, start in (("CSAIL", "odometry"), ("CSAIL", "chordal"), ("smallGrid3D", "odometry")):
        if not (graphs / f"{name}.g2o").is_file():
            skipped.append(f"g2o {name} ({graphs} not found)")
            continue
        (work / "g2o").mkdir(exist_ok=True)
        cli("optimize", graphs / f"{name}.g2o", "--start", start, "--out", work / "g2o" / f"{name}-{start}.g2o")

    if (DATA / "mrclam" / "Barcodes.dat").is_file():
        mrclam(work / "mrclam")
    else:
        skipped.append(f"MR.CLAM ({DATA / 'mrclam'} not found)")
    return skipped


def mrclam(out: Path) -> None:
    """Cooperative localisation's poses, each robot's as text (x y theta per tick)."""
    import numpy as np

    from platoon_slam.modes import cooperative
    from platoon_slam.datasets import mrclam as reader

    out.mkdir()
    data = reader.read(DATA / "mrclam")
    for label, loc in (
        ("odometry", cooperative.localise(data, cooperative=False)),
        ("robots", cooperative.localise(data)),
    ):
        for r, poses in enumerate(loc.poses):
            np.savetxt(out / f"{label}_robot{r + 1}.txt", np.column_stack([loc.stamps, poses]), fmt="%.9g")


def digest(path: Path) -> str:
    """The file's sha256; summary.json's without the timings, a LAS/LAZ file's without the day
    it was written (its header's creation day and year, bytes 90-93)."""
    data = path.read_bytes()
    if path.name == "summary.json":
        summary = {k: v for k, v in json.loads(data).items() if not k.startswith(TIMINGS)}
        data = json.dumps(summary, sort_keys=True).encode()
    if path.suffix in (".las", ".laz") and data[:4] == b"LASF":
        data = data[:90] + bytes(4) + data[94:]
    return hashlib.sha256(data).hexdigest()


def hashes(work: Path) -> dict[str, str]:
    return {
        p.relative_to(work).as_posix(): digest(p) for p in sorted(work.rglob("*")) if p.is_file() and p.name != MARKER
    }


def read_stored() -> tuple[dict[str, str], Path]:
    """The stored hashes and the work folder they were made in."""
    found, work = {}, WORK
    for line in STORED.read_text().splitlines():
        if line.startswith("# work "):
            work = Path(line[len("# work ") :])
        elif line and not line.startswith("#"):
            value, name = line.split(maxsplit=1)
            found[name] = value
    return found, work


def cpu() -> str:
    """The processor's model name (the list holds for it alone)."""
    from results import cpu_model

    model = cpu_model()
    return f"{platform.machine()} {model}" if model else platform.machine()


ABOUT = """Every mode's outputs (every method on both tubes and the hallway, faults, CARMEN, URG, hannover1, g2o,
MR.CLAM; mesh, export, view, evaluate) against the sha256 list `benchmarks/golden.sha256`."""


def _by_name(paths: list[str]) -> str:
    """The differing files by name: 'config.yaml in 12 folders (a/b, ...)'."""
    folders: dict[str, list[str]] = {}
    for path in paths:
        folder, _, name = path.rpartition("/")
        folders.setdefault(name, []).append(folder or ".")
    return "; ".join(f"{name} in {_folders(where)}" for name, where in folders.items())


def _folders(where: list[str]) -> str:
    shown = ", ".join(where[:3]) + (", ..." if len(where) > 3 else "")
    return f"{len(where)} folder{'s' if len(where) > 1 else ''} ({shown})"


def record_run(verdict: str, minutes: float, differ: list[str]) -> None:
    """This run's row in results/golden.json, after the earlier runs against the same stored list."""
    import json

    from results import RESULTS, Results, commit

    listed = STORED.read_text().splitlines()[0]
    path = RESULTS / "golden.json"
    earlier = json.loads(path.read_text()) if path.is_file() else {}
    # The run that wrote the list, and this one (the runs between are git's history).
    rows = earlier["tables"][0]["rows"][:1] if (earlier.get("data") or {}).get("list") == listed else []
    results = Results("golden", "Refactoring guard: every output byte for byte", ABOUT)
    results.table(["commit", "files", "time"], [*rows, [commit(), verdict, f"{minutes:.1f} min"]])
    if differ:
        results.note(f"Not identical at {commit()}: {_by_name(differ)}.")
    results.data = {"list": listed}
    results.seconds = 60 * minutes
    results.save()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help=f"store the hashes in {STORED.name} instead of comparing")
    parser.add_argument(
        "--work",
        type=Path,
        help=f"the work folder, emptied first (default {WORK}; when comparing, the one the list was written in)",
    )
    parser.add_argument("--keep", action="store_true", help="keep the outputs")
    args = parser.parse_args()
    if not args.write and not STORED.is_file():
        parser.error(f"{STORED} not found: run with --write first")
    stored, stored_work = read_stored() if not args.write else ({}, WORK)
    work = (args.work or stored_work).resolve()
    if not args.write and work != stored_work:
        parser.error(f"the list was written in {stored_work}: compare there (outputs hold their inputs' paths)")
    if work.is_dir() and any(work.iterdir()) and not (work / MARKER).is_file():
        parser.error(f"{work} holds files this script did not write: give another --work")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    (work / MARKER).touch()
    started = time.perf_counter()
    platoon_cases(work)
    skipped = real_cases(work)
    found = hashes(work)
    if not args.keep:
        shutil.rmtree(work)
    for name in skipped:
        print(f"skipped: {name}", file=sys.stderr)
    minutes = (time.perf_counter() - started) / 60
    if args.write:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE
        ).stdout.strip()
        header = (
            f"# benchmarks/golden.py at {commit}, {time.strftime('%Y-%m-%d')}, {cpu()}, "
            f"Python {platform.python_version()}; {len(found)} files\n# work {work}\n"
        )
        STORED.write_text(header + "".join(f"{value}  {name}\n" for name, value in found.items()))
        print(f"{len(found)} hashes written to {STORED} ({minutes:.1f} min)")
        return 0
    changed = sorted(n for n in found if n in stored and stored[n] != found[n])
    missing, new = sorted(set(stored) - set(found)), sorted(set(found) - set(stored))
    for label, names in (("differs", changed), ("missing", missing), ("new", new)):
        for name in names:
            print(f"{label}: {name}")
    same = len(found) - len(changed) - len(new)
    verdict = f"{same} of {len(stored)} identical" + (
        f"; {len(changed)} differ, {len(missing)} missing, {len(new)} new" if changed or missing or new else ""
    )
    print(f"{verdict} ({minutes:.1f} min)")
    record_run(verdict, minutes, changed + missing + new)
    return 1 if changed or missing or new else 0


if __name__ == "__main__":
    sys.exit(main())
