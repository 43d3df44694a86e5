"""The paper's sand-pit calibration (Sec. 4.2) in simulation: the lead stands still, the
follower is placed around it and measures the lead's relative pose; the errors against ground
truth give the panel error model the graph uses."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..config import MappingConfig, PanelErrorModel, SimulationConfig
from ..geometry import se2
from ..formats import atomic
from ..formats.bag_writer import BagRecorder
from ..platoon import error_model
from ..platoon.meter import PanelMeter
from .simulator import PlatoonSimulator
from .worlds import build_world

SEPARATIONS = np.linspace(0.8, 3.2, 7)  # lead base to follower base (m)
BEARINGS = np.radians(np.linspace(-45, 45, 7))  # where the follower stands, seen from the lead's rear
NEAR = (2.5, math.radians(30.0))  # the paper's region of ~2 cm error: separation (m), |relative angle| (rad)


def sand_pit_errors(
    cfg: SimulationConfig,
    placements: int,
    seed: int = 0,
    mapping: MappingConfig = MappingConfig(),
    progress: Callable[[], None] = lambda: None,
) -> np.ndarray:
    """Rows (separation m, |relative heading| rad, position error m, heading error rad) over
    7 separations x 7 bearings x ``placements`` (random heading, 5 degrees); NaN errors where
    the panel was not found."""
    world = build_world(cfg.world, seed)
    rng = np.random.default_rng(seed)
    meter = PanelMeter(mapping)
    rows = []
    with tempfile.TemporaryDirectory() as tmp, BagRecorder(Path(tmp) / "pit.mcap") as rec:
        sim = PlatoonSimulator(cfg, world, rec, np.random.SeedSequence(seed))
        sim.place(0, 0.0, 0.0, 0.0, 0.0)
        for sep in SEPARATIONS:
            for bearing in BEARINGS:
                for _ in range(placements):
                    x, y = -sep * math.cos(bearing), -sep * math.sin(bearing)
                    sim.place(1, x, y, math.atan2(-y, -x) + math.radians(rng.normal(0, 5)), 0.0)
                    T = meter.measure(sim.scan(1, 0.0), None)
                    true = se2.inverse(se2.from_xytheta(*sim.true_pose2d(1))) @ se2.from_xytheta(*sim.true_pose2d(0))
                    rho, theta = float(np.hypot(*true[:2, 2])), abs(float(se2.to_xytheta(true)[2]))
                    if T is None:
                        rows.append((rho, theta, np.nan, np.nan))
                    else:
                        e = se2.to_xytheta(se2.inverse(true) @ T)
                        rows.append((rho, theta, math.hypot(e[0], e[1]), abs(e[2])))
                    progress()
    return np.array(rows)


def fit_panel_error(rows: np.ndarray, order: int = 4) -> PanelErrorModel:
    """The error model through the RMS errors of each grid cell (the placements at one
    separation and bearing), found panels only."""
    per_cell = len(rows) // (len(SEPARATIONS) * len(BEARINGS))
    cells = rows.reshape(len(SEPARATIONS) * len(BEARINGS), per_cell, 4)
    keep = [c[np.isfinite(c[:, 2])] for c in cells]
    keep = [c for c in keep if len(c) >= 2]
    rho = np.array([c[:, 0].mean() for c in keep])
    theta = np.array([c[:, 1].mean() for c in keep])
    position = np.array([math.sqrt(np.mean(c[:, 2] ** 2)) for c in keep])
    heading = np.array([math.degrees(math.sqrt(np.mean(c[:, 3] ** 2))) for c in keep])
    return error_model.fit(rho, theta, position, heading, order)


def region_errors(rows: np.ndarray) -> dict:
    """For the paper's near region (``NEAR``) and for every placement: how many placements,
    the share where the panel was found, and the RMS position (m) and heading (deg) errors."""
    found = np.isfinite(rows[:, 2])
    near = (rows[:, 0] < NEAR[0]) & (rows[:, 1] < NEAR[1])
    out = {}
    for name, sel in (("near", near), ("all", np.ones(len(rows), bool))):
        ok = sel & found
        out[name] = {
            "placements": int(sel.sum()),
            "found": float(ok.sum() / max(sel.sum(), 1)),
            "position_rms_m": float(np.sqrt(np.mean(rows[ok, 2] ** 2))),
            "heading_rms_deg": float(np.degrees(np.sqrt(np.mean(rows[ok, 3] ** 2)))),
        }
    return out


def write_model(path: Path, model: PanelErrorModel, made_by: str) -> None:
    """The model as a mapping configuration file (for `platoon-slam map --config`)."""
    import yaml

    atomic.write_text(
        path,
        f"# panel error model: {made_by}\n"
        + yaml.safe_dump({"graph": {"panel": {"error_model": model.model_dump(mode="json")}}}, sort_keys=False),
    )
