"""Cooperative localisation on UTIAS MR.CLAM (five real robots, issue 6): each robot's RMS
position and heading error against Vicon, from its odometry alone, with the robot-to-robot
range and bearing measurements (the platoon idea), and with the landmarks too.

    python benchmarks/bench_mrclam.py [--data ../shared/data/mrclam]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

DEFAULT_DATA = (
    Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "mrclam"
)


def main() -> None:
    from platoon_slam.modes import cooperative as co
    from platoon_slam.datasets import mrclam

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    args = parser.parse_args()
    data = mrclam.read(args.data)
    runs = {
        "odometry only": co.localise(data, cooperative=False),
        "robot-robot measurements": co.localise(data),
        "robot-robot and landmarks": co.localise(data, co.CooperativeConfig(landmarks=True)),
    }
    print(
        f"{platform.node()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print("| robot | " + " | ".join(f"{name}: position (m), heading (°)" for name in runs) + " |")
    print("|---|" + "---:|" * len(runs))
    table = {name: co.errors(loc, data) for name, loc in runs.items()}
    for r in range(len(data.robots)):
        print(f"| {r + 1} | " + " | ".join(f"{table[n][r][0]:.2f}, {table[n][r][1]:.1f}" for n in runs) + " |")
    print(
        "| measurements used, seconds | "
        + " | ".join(f"{loc.measurements}, {loc.seconds:.0f} s" for loc in runs.values())
        + " |"
    )


if __name__ == "__main__":
    main()
