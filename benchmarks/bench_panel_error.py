"""The paper's sand-pit experiment (Sec. 4.2): panel measurement error against separation and
relative angle, for the laser noise settings (default: fitted to a real URG-04LX).

    python benchmarks/bench_panel_error.py [--placements 5]

The lead stands still; the follower is placed at 49 positions (7 separations x 7 bearings),
each `--placements` times with a random heading, and measures the lead's relative pose
(simulation/calibration.py, which `platoon-slam calibrate` fits the graph's error model to).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from platoon_slam.config import validate
from platoon_slam.simulation.calibration import BEARINGS, SEPARATIONS, sand_pit_errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--placements", type=int, default=5)
    args = parser.parse_args()
    print(
        f"# {time.strftime('%Y-%m-%d')}: panel measurement error in the sand pit, "
        f"{len(SEPARATIONS) * len(BEARINGS)} positions x {args.placements} placements"
    )
    print("\n| profile | region | detected | position error median / 95 % (m) | heading error median / 95 % (deg) |")
    print("|---|---|---:|---:|---:|")
    import yaml

    paper = yaml.safe_load((Path(__file__).parents[1] / "configs" / "paper.yaml").read_text())
    profiles = (
        ("default: urg04lx noise (fitted to real logs), rigid panel", {}),
        ("configs/paper.yaml: urg04lx noise, swaying panel", paper),
        ("laser 'percent' 3 % (the paper's sensor figure)", {"laser": {"noise": "percent", "noise_percent": 3.0}}),
    )
    for label, extra in profiles:
        cfg = validate({"world": {"type": "sandpit"}, **extra})
        rows = sand_pit_errors(cfg, args.placements, seed=0)
        rows[:, 1], rows[:, 3] = np.degrees(rows[:, 1]), np.degrees(rows[:, 3])
        for region, sel in (
            ("< 2.5 m and < 30°", (rows[:, 0] < 2.5) & (rows[:, 1] < 30)),
            ("all", np.ones(len(rows), bool)),
        ):
            r = rows[sel]
            ok = np.isfinite(r[:, 2])
            pos, ang = r[ok, 2], r[ok, 3]
            print(
                f"| {label} | {region} | {ok.mean():.0%} | {np.median(pos):.4f} / {np.percentile(pos, 95):.4f} | "
                f"{np.median(ang):.2f} / {np.percentile(ang, 95):.2f} |"
            )


if __name__ == "__main__":
    main()
