"""Cooperative localisation on UTIAS MR.CLAM (five real robots, issue 6): each robot's RMS
position and heading error against Vicon, from its odometry alone, with the robot-to-robot
range and bearing measurements (the platoon idea), and with the landmarks too.

    python benchmarks/bench_mrclam.py [--data ../shared/data/mrclam]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from results import Results

ABOUT = """Five real robots for 1,900 s: RMS error against Vicon at every 0.2 s tick, each robot started at
its first Vicon pose. Range and bearing between the robots fix the formation; the landmarks fix
where it is."""

DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "mrclam"
)


def main() -> None:
    from platoon_slam.config import CooperativeConfig
    from platoon_slam.modes import cooperative as co
    from platoon_slam.datasets import mrclam

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    args = parser.parse_args()
    data = mrclam.read(args.data)
    runs = {
        "odometry only": co.localise(data, cooperative=False),
        "robot-robot measurements": co.localise(data),
        "robot-robot and landmarks": co.localise(data, CooperativeConfig(landmarks=True)),
    }
    table = {name: co.errors(loc, data) for name, loc in runs.items()}
    rows = [
        [str(r + 1), *(f"{table[n][r][0]:.2f}, {table[n][r][1]:.1f}" for n in runs)] for r in range(len(data.robots))
    ]
    rows.append(
        ["measurements used, seconds", *(f"{loc.measurements:,}, {loc.seconds:.0f} s" for loc in runs.values())]
    )
    results = Results("mrclam", "Cooperative localisation on MR.CLAM (five real robots)", ABOUT)
    results.table(["robot", *(f"{name}: position (m), heading (°)" for name in runs)], rows)
    results.data = {name: [list(map(float, e)) for e in errors] for name, errors in table.items()}
    results.save()


if __name__ == "__main__":
    main()
