"""The paper's sand-pit experiment (Sec. 4.2): panel measurement error against separation and
relative angle, for the laser noise settings (default: fitted to a real URG-04LX).

    python benchmarks/bench_panel_error.py [--placements 5]

The lead stands still; the follower is placed at 49 positions (7 separations x 7 bearings),
each `--placements` times with a random heading, and measures the lead's relative pose
(simulation/calibration.py, which `platoon-slam calibrate` fits the graph's error model to).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from results import Results

from platoon_slam.config import validate
from platoon_slam.simulation.calibration import BEARINGS, SEPARATIONS, sand_pit_errors

ABOUT = """The follower measures the standing lead's pose from 49 positions (0.8–3.2 m × −45…45°), each with
a random 5° heading error; the paper reports ≈ 0.02 m within 2.5 m and 30°. Profiles: our laser fitted
to real URG-04LX logs; `configs/paper.yaml` (the panel sways on its mast); the paper's "3 %" as noise."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--placements", type=int, default=5)
    args = parser.parse_args()
    import yaml

    paper = yaml.safe_load((Path(__file__).parents[1] / "configs" / "paper.yaml").read_text())
    profiles = (
        ("default (rigid panel)", {}),
        ("configs/paper.yaml (swaying panel)", paper),
        ("3 % range noise", {"laser": {"noise": "percent", "noise_percent": 3.0}}),
    )
    results = Results("panel_error", "The panel measurement in the sand pit (paper Sec. 4.2)", ABOUT)
    rows = []
    for label, extra in profiles:
        cfg = validate({"world": {"type": "sandpit"}, **extra})
        errors = sand_pit_errors(cfg, args.placements, seed=0)
        errors[:, 1], errors[:, 3] = np.degrees(errors[:, 1]), np.degrees(errors[:, 3])
        for region, sel in (
            ("all", np.ones(len(errors), bool)),
            ("< 2.5 m and < 30°", (errors[:, 0] < 2.5) & (errors[:, 1] < 30)),
        ):
            r = errors[sel]
            ok = np.isfinite(r[:, 2])
            pos, ang = r[ok, 2], r[ok, 3]
            rows.append(
                [
                    label if region == "all" else "",
                    region,
                    f"{ok.mean():.0%}",
                    f"{np.median(pos):.4f} / {np.percentile(pos, 95):.4f}",
                    f"{np.median(ang):.2f} / {np.percentile(ang, 95):.2f}",
                ]
            )
    columns = ["profile", "region", "detected", "position error median / 95 % (m)", "heading error median / 95 % (°)"]
    results.table(columns, rows)
    results.note(
        f"{len(SEPARATIONS) * len(BEARINGS)} positions × {args.placements} placements, seed 0; paper: ≈ 0.02 m."
    )
    results.save()


if __name__ == "__main__":
    main()
