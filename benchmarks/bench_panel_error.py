"""The paper's sand-pit experiment (Sec. 4.2): panel measurement error against separation and
relative angle, for the laser noise settings (default: fitted to a real URG-04LX).

    python benchmarks/bench_panel_error.py [--placements 5]

The lead stands still; the follower is placed at 49 positions (7 separations x 7 bearings),
each `--placements` times with a random heading, and measures the lead's relative pose.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from platoon_slam.config import MappingConfig, SimulationConfig, validate
from platoon_slam.geometry import se2
from platoon_slam.io.bag_writer import BagRecorder
from platoon_slam.pipeline import PlatoonMapper
from platoon_slam.simulation.simulator import PlatoonSimulator
from platoon_slam.simulation.worlds import build_world

SEPARATIONS = np.linspace(0.8, 3.2, 7)  # lead base to follower base (m)
BEARINGS = np.radians(np.linspace(-45, 45, 7))  # where the follower stands, seen from the lead's rear


def measure(cfg: SimulationConfig, placements: int, seed: int) -> np.ndarray:
    world = build_world(cfg.world, seed)
    rng = np.random.default_rng(seed)
    mapper = PlatoonMapper(MappingConfig())
    rows = []
    with tempfile.TemporaryDirectory() as tmp, BagRecorder(Path(tmp) / "pit.mcap") as rec:
        sim = PlatoonSimulator(cfg, world, rec, np.random.SeedSequence(seed))
        sim.place(0, 0.0, 0.0, 0.0, 0.0)
        for sep in SEPARATIONS:
            for bearing in BEARINGS:
                for _ in range(placements):
                    x, y = -sep * math.cos(bearing), -sep * math.sin(bearing)
                    facing = math.atan2(-y, -x) + math.radians(rng.normal(0, 5))
                    sim.place(1, x, y, facing, 0.0)
                    scan = sim.scan(1, 0.0)
                    T = mapper.measure(scan, None)
                    true = se2.inverse(se2.from_xytheta(*sim.true_pose2d(1))) @ se2.from_xytheta(*sim.true_pose2d(0))
                    rel_angle = abs(math.degrees(se2.to_xytheta(true)[2]))
                    if T is None:
                        rows.append((sep, rel_angle, np.nan, np.nan))
                        continue
                    e = se2.to_xytheta(se2.inverse(true) @ T)
                    rows.append((sep, rel_angle, math.hypot(e[0], e[1]), abs(math.degrees(e[2]))))
    return np.array(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--placements", type=int, default=5)
    args = parser.parse_args()
    print(f"# {time.strftime('%Y-%m-%d')}: panel measurement error in the sand pit, "
          f"{len(SEPARATIONS) * len(BEARINGS)} positions x {args.placements} placements")
    print("\n| profile | region | detected | position error median / 95 % (m) | heading error median / 95 % (deg) |")
    print("|---|---|---:|---:|---:|")
    import yaml

    paper = yaml.safe_load((Path(__file__).parents[1] / "configs" / "paper.yaml").read_text())
    profiles = (("default: urg04lx noise (fitted to real logs), rigid panel", {}),
                ("configs/paper.yaml: urg04lx noise, swaying panel", paper),
                ("laser 'percent' 3 % (the paper's sensor figure)", {"laser": {"noise": "percent", "noise_percent": 3.0}}))
    for label, extra in profiles:
        cfg = validate({"world": {"type": "sandpit"}, **extra})
        rows = measure(cfg, args.placements, seed=0)
        for region, sel in (("< 2.5 m and < 30°", (rows[:, 0] < 2.5) & (rows[:, 1] < 30)),
                            ("all", np.ones(len(rows), bool))):
            r = rows[sel]
            ok = np.isfinite(r[:, 2])
            pos, ang = r[ok, 2], r[ok, 3]
            print(f"| {label} | {region} | {ok.mean():.0%} | {np.median(pos):.4f} / {np.percentile(pos, 95):.4f} | "
                  f"{np.median(ang):.2f} / {np.percentile(ang, 95):.2f} |")


if __name__ == "__main__":
    main()
