"""Sec. 4.2, second part: the platoon drives a rectangular loop in the sand pit; the error
growth the panel error model predicts (propagated along the path) against the actual error
growth, fitted by a line whose slope the paper gives as about 20 mm per metre (its Fig. 9).
Mapped by Eqs. 1-4 alone (`platoon`): an open sand pit has nothing for ICP to register."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..outputs import figures
from . import mean_std, recording_path
from .document import Document, Figure, Heading, Paragraph, Table

TITLE = "Error growth in the sand pit"
SECTION = "4.2"
SEEDS = 5
RECTANGLE = (8.0, 5.0)  # one 26 m loop
PAPER = {"slope_mm_per_m": 20.0}


def simulation(seed: int) -> dict:
    return {"seed": seed, "world": {"type": "sandpit", "rectangle": list(RECTANGLE)}}


def run_seed(seed: int, recording: Path, folder: Path, mapping: dict, sim: dict) -> dict:
    from ..config import MappingConfig, merge
    from ..geometry.polyline import path_lengths
    from ..outputs.platoon import write_outputs
    from ..mapper import map_recording
    from ..platoon.error_model import propagate
    from .mapping_runs import true_path

    cfg = MappingConfig.model_validate(merge(mapping, {"method": "platoon"}))
    result = map_recording(recording, cfg)
    write_outputs(result, folder / "platoon", overwrite=True, source=str(recording))
    estimate = result.trajectory(cfg.lead)[1][:, :3, 3]
    truth = true_path(recording, folder / "platoon")
    travelled = path_lengths(truth[:, :2])
    error = np.linalg.norm(estimate[:, :2] - truth[:, :2], axis=1)
    # The prediction follows the same measurements; a cycle without both panels breaks the chain there.
    steps = [(c.measured.T_F_L_1, c.measured.T_F_L_2) for c in result.cycles[1:]]
    complete = next((k for k, (a, b) in enumerate(steps) if a is None or b is None), len(steps))
    covariances = propagate(cfg.graph, [(a, b) for a, b in steps[:complete] if a is not None and b is not None])
    predicted = [0.0] + [float(np.sqrt(np.trace(P[:2, :2]))) for P in covariances]
    slope = float(np.polyfit(travelled, error, 1)[0])
    return {
        "travelled_m": travelled.tolist(),
        "error_m": error.tolist(),
        "predicted_m": predicted,
        "slope_mm_per_m": 1000 * slope,
        "end_error_m": float(error[-1]),
        "path_m": float(travelled[-1]),
        "cycles_predicted": complete,
    }


def report(doc: Document, saved: dict, folder: Path) -> None:
    results = saved["results"]
    rows = [
        [
            str(r["seed"]),
            f"{r['path_m']:.1f}",
            f"{r['end_error_m']:.3f}",
            f"{r['slope_mm_per_m']:.1f}",
            f"{1000 * r['predicted_m'][-1] / max(r['travelled_m'][len(r['predicted_m']) - 1], 1e-9):.1f}",
        ]
        for r in results
    ]
    rows.append(
        [
            "mean ± std",
            "—",
            mean_std(r["end_error_m"] for r in results),
            mean_std((r["slope_mm_per_m"] for r in results), 1),
            "—",
        ]
    )
    rows.append(["the paper (real sand pit)", "—", "—", f"≈ {PAPER['slope_mm_per_m']:.0f}", "—"])
    doc.add(
        Heading("Actual and predicted error growth"),
        Paragraph(
            f"The platoon drives a {RECTANGLE[0]:.0f} × {RECTANGLE[1]:.0f} m rectangle in the sand pit "
            "(wheel odometry slips on sand; the panel alone locates the robots). Actual error: the lead's "
            "position error at each scan against the distance it travelled; its slope: a least-squares line. "
            "Predicted: the panel error model's covariance propagated along the same measurements "
            "(`error_model.propagate`), as RMS position error; its growth here is the end value over the path."
        ),
        Table(
            ["seed", "path (m)", "end error (m)", "actual growth, fitted slope (mm/m)", "predicted growth (mm/m)"], rows
        ),
    )
    fig = _growth_figure(results)
    path = figures.save(fig, folder / "figures" / "error_growth")
    doc.add(Figure(path, "Actual and predicted error growth against distance travelled, like the paper's Fig. 9."))
    seed = saved["seeds"][0]
    doc.add(
        Paragraph(
            f"Seed {seed}'s trajectories: `{(folder / f'seed_{seed}' / 'platoon').relative_to(folder)}`; "
            f"its recording: `{recording_path(folder, seed).relative_to(folder)}`."
        )
    )


def _growth_figure(results: list[dict]):
    """Each seed's actual and predicted error against distance, and the fit through all."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, r in enumerate(results):
        t = np.array(r["travelled_m"])
        ax.plot(
            t,
            1000 * np.array(r["error_m"]),
            color="#2b73d6",
            lw=0.8,
            alpha=0.6,
            label="actual (each seed)" if k == 0 else None,
        )
        ax.plot(
            t[: len(r["predicted_m"])],
            1000 * np.array(r["predicted_m"]),
            color="#e08a1e",
            lw=0.8,
            alpha=0.8,
            label="predicted RMS (each seed)" if k == 0 else None,
        )
    t = np.concatenate([r["travelled_m"] for r in results])
    e = np.concatenate([r["error_m"] for r in results])
    slope, intercept = np.polyfit(t, e, 1)
    line = np.linspace(0, t.max(), 10)
    ax.plot(
        line,
        1000 * (slope * line + intercept),
        color="#d6402a",
        lw=2,
        label=f"linear fit, all seeds: {1000 * slope:.1f} mm/m",
    )
    ax.set_xlabel("distance travelled by the lead (m)")
    ax.set_ylabel("lead position error (mm)")
    ax.legend()
    return fig


def headline(saved: dict) -> list[tuple[str, str, str]]:
    return [
        ("error growth in the sand pit (mm/m)", mean_std((r["slope_mm_per_m"] for r in saved["results"]), 1), "≈ 20")
    ]
