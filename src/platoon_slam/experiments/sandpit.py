"""Sec. 4.2: the lead stands still in the sand pit, the follower is placed at 49 positions
(7 separations x 7 bearings) 5 times each and measures the lead's relative pose. The paper
fitted a 4th-order polynomial to the error (its Fig. 8): about 0.02 m below 2.5 m and 30°.

The same functions fit the model the graph method uses by default
(`platoon-slam calibrate --placements 10 --seed 0` wrote `data/panel_error_default.yaml`,
and a test checks that it still does): this experiment's model is written beside its report
in the same form, for `platoon-slam map --config`."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..outputs import figures
from . import mean_std
from ..formats import atomic
from .document import Document, Figure, Heading, Paragraph, Table

TITLE = "The sand pit: the panel measurement's error"
SECTION = "4.2"
SEEDS = 3
PLACEMENTS = 5  # the paper's
NEEDS_RECORDING = False  # it places the robots itself
PAPER = {"position_m": 0.02}  # below calibration.NEAR: 2.5 m and 30°


def simulation(seed: int) -> dict:
    return {"seed": seed, "world": {"type": "sandpit"}}


def run_seed(seed: int, recording, folder: Path, mapping: dict, sim: dict) -> dict:
    from ..config import MappingConfig, validate
    from ..simulation.calibration import region_errors, sand_pit_errors

    rows = sand_pit_errors(validate(sim), PLACEMENTS, seed, MappingConfig.model_validate(mapping))
    folder.mkdir(parents=True, exist_ok=True)
    with atomic.replacing(folder / "errors.csv") as tmp:
        np.savetxt(
            tmp,
            rows,
            delimiter=",",
            fmt="%.6f",
            header="separation_m,abs_relative_heading_rad,position_error_m,heading_error_rad",
            comments="",
        )
    return {"rows": rows.tolist(), **region_errors(rows)}


def report(doc: Document, saved: dict, folder: Path) -> None:
    from ..config import _default_panel_error_model
    from ..simulation.calibration import NEAR, fit_panel_error, write_model

    results = saved["results"]
    per_seed = [np.array(r["rows"]) for r in results]
    # One model from all seeds' placements: cell by cell, the seeds are more placements.
    model = fit_panel_error(np.concatenate([r.reshape(49, -1, 4) for r in per_seed], axis=1).reshape(-1, 4))
    path = folder / "panel_error.yaml"
    write_model(path, model, f"sand pit experiment, seeds {saved['seeds']}, {PLACEMENTS} placements each")
    rows = []
    for region, label in (("near", f"< {NEAR[0]} m and < {math.degrees(NEAR[1]):.0f}°"), ("all", "all 49 positions")):
        stats = [r[region] for r in results]
        rows.append(
            [
                label,
                f"{np.mean([s['found'] for s in stats]):.0%}",
                mean_std((s["position_rms_m"] for s in stats), 4),
                mean_std((s["heading_rms_deg"] for s in stats), 2),
                f"≈ {PAPER['position_m']}" if region == "near" else "—",
            ]
        )
    doc.add(
        Heading("Error of the relative pose"),
        Paragraph(
            f"The follower at 7 separations (0.8–3.2 m) × 7 bearings (±45°) from the lead's rear, "
            f"{PLACEMENTS} placements each (heading jittered 5°), per seed; errors against the true relative "
            "pose; RMS over the placements where the panel was found."
        ),
        Table(["region", "panel found", "position RMS (m)", "heading RMS (°)", "the paper (m)"], rows),
    )
    shipped = _default_panel_error_model()
    probes = [(1.0, 0.1), (2.0, 0.3), (2.5, 0.5), (3.0, 0.8)]
    compare = [
        [
            f"{rho:.1f} m, {math.degrees(theta):.0f}°",
            f"{1000 * _position(model, rho, theta):.1f}",
            f"{1000 * _position(shipped, rho, theta):.1f}",
        ]
        for rho, theta in probes
    ]
    doc.add(
        Heading("The model (4th-order polynomial in separation and relative angle)"),
        Paragraph(
            f"Fitted to the RMS error of each of the 49 cells over all seeds, written to `{path.name}` "
            "(use it with `platoon-slam map --config`). Beside it, the model the graph uses by default "
            "(`platoon-slam calibrate --placements 10 --seed 0`, the same functions): position RMS in mm."
        ),
        Table(["separation, relative angle", "this experiment (mm)", "the default model (mm)"], compare),
        Figure(
            _figure(np.vstack(per_seed), model, folder / "figures" / "sandpit_error"),
            "Measured position error of every placement (dots, by relative angle) and the fitted model "
            "(lines at three angles; right: over separation and angle), like the paper's Fig. 8; the box marks "
            "the paper's < 2.5 m and < 30° region.",
        ),
    )


def _position(model, rho: float, theta: float) -> float:
    from ..geometry import se2
    from ..platoon import error_model

    T = se2.from_xytheta(rho, 0.0, theta)
    return error_model.sigmas(model, T)[0] * math.sqrt(2.0)  # back from per-axis sigma to the norm's RMS


def _figure(rows: np.ndarray, model, path: Path) -> Path:
    found = np.isfinite(rows[:, 2])
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    dots = left.scatter(rows[found, 0], 1000 * rows[found, 2], c=np.degrees(rows[found, 1]), s=5, cmap="viridis")
    rho = np.linspace(model.separation_range[0], model.separation_range[1], 60)
    for deg in (5, 20, 40):
        left.plot(rho, [1000 * _position(model, r, math.radians(deg)) for r in rho], lw=1.5, label=f"model at {deg}°")
    left.set_xlabel("separation (m)")
    left.set_ylabel("position error (mm)")
    left.legend()
    fig.colorbar(dots, ax=left, label="relative angle (°)")
    theta = np.linspace(model.angle_range[0], model.angle_range[1], 50)
    grid = np.array([[1000 * _position(model, r, t) for r in rho] for t in theta])
    cs = right.contourf(rho, np.degrees(theta), grid, levels=12, cmap="magma")
    from ..simulation.calibration import NEAR

    near_rho, near_deg = NEAR[0], math.degrees(NEAR[1])
    right.plot([rho[0], near_rho, near_rho], [near_deg, near_deg, np.degrees(theta[0])], color="w", lw=1.2, ls="--")
    right.set_xlabel("separation (m)")
    right.set_ylabel("relative angle (°)")
    fig.colorbar(cs, ax=right, label="model position RMS (mm)")
    return figures.save(fig, path)


def headline(saved: dict) -> list[tuple[str, str, str]]:
    values = [r["near"]["position_rms_m"] for r in saved["results"]]
    return [("panel position error, < 2.5 m and < 30° (m)", mean_std(values, 4), "≈ 0.02")]
