"""Sec. 4.1: the rectangular hallway loop, 79.64 m, 85 lead scans about 1 m apart, back to
the start. The paper: about 5 m end error without ICP, 0.63 m with it, and a mapped
rectangle of 22.59 x 17.91 m against 21.96 x 17.86 m (its Fig. 7)."""

from __future__ import annotations

from pathlib import Path

from . import mean_std, recording_path
from .document import Document, Figure, Heading, Paragraph, Table

TITLE = "The hallway loop"
SECTION = "4.1"
SEEDS = 3
METHODS = {
    "odometry": {"method": "odometry"},
    "platoon": {"method": "platoon"},
    "platoon-icp": {"method": "platoon-icp"},
    "graph": {"method": "graph"},
}
PAPER = {"platoon": {"end_m": 5.0}, "platoon-icp": {"end_m": 0.63, "sides_m": (22.59, 17.91)}}
FIGURE = {
    "platoon": "(a) before ICP: Eqs. 1-4 alone",
    "platoon-icp": "(b) after ICP (the paper's method)",
    "graph": "(c) the fused graph (ours, the default)",
}


def simulation(seed: int) -> dict:
    return {"seed": seed, "world": {"type": "hallway"}, "platoon": {"lead_step": 79.64 / 84}}  # 85 scans


def run_seed(seed: int, recording: Path, folder: Path, mapping: dict, sim: dict) -> dict:
    from .mapping_runs import map_methods

    return {"methods": map_methods(recording, folder, METHODS, mapping, view="graph")}


def report(doc: Document, saved: dict, folder: Path) -> None:
    from .mapping_runs import top_views, true_path

    results = saved["results"]
    true_sides = results[0]["methods"]["graph"]["rectangle"]["true_m"]
    rows = []
    for name in METHODS:
        per_seed = [r["methods"][name] for r in results]
        rows.append(
            [
                name,
                str(per_seed[0]["scans"]),
                mean_std(m["lead"]["end_error_m"] for m in per_seed),
                mean_std(m["rectangle"]["mapped_m"][0] for m in per_seed),
                mean_std(m["rectangle"]["mapped_m"][1] for m in per_seed),
                mean_std(max(abs(e) for e in m["rectangle"]["error_m"]) for m in per_seed),
                mean_std((sum(c["accepted"] for c in m["loop_closures"]) for m in per_seed), 1),
            ]
        )
    rows.append(["the paper, before ICP", "85", "≈ 5", "—", "—", "—", "—"])
    rows.append(["the paper, after ICP", "85", "0.63", "22.59", "17.91", f"{22.59 - true_sides[0]:.2f}", "—"])
    doc.add(
        Heading("End error and the mapped rectangle"),
        Paragraph(
            f"The rectangle's sides are measured on the map as the paper did (`metrics.rectangle_sides`: the "
            f"corridors' wall planes), against the true {true_sides[0]:.2f} × {true_sides[1]:.2f} m; the end "
            "error is the lead's distance from its true end position (it returns to its start)."
        ),
        Table(
            [
                "method",
                "scans",
                "end error (m)",
                "side x (m)",
                "side y (m)",
                "larger side error (m)",
                "loop closures accepted",
            ],
            rows,
        ),
    )
    seed = saved["seeds"][0]
    seed_dir = folder / f"seed_{seed}"
    truth = true_path(recording_path(folder, seed), seed_dir / "graph")
    path = top_views(seed_dir, FIGURE, folder / "figures" / "hallway_maps", truth, legend="center")
    doc.add(
        Heading("The maps (like the paper's Fig. 7)"),
        Figure(
            path,
            f"Seed {seed}: the hallway mapped before ICP, after ICP and by the graph; the robots start at "
            "the blue star and stop at the red star; dashed: the true lead path.",
        ),
        Paragraph(f"Look around in 3D and measure: `{(seed_dir / 'graph' / 'view.html').relative_to(folder)}`."),
    )


def headline(saved: dict) -> list[tuple[str, str, str]]:
    """(figure, ours, the paper's) for the index of `experiment all`."""
    from . import mean_std

    ms = [r["methods"] for r in saved["results"]]
    return [
        ("hallway end error, after ICP (m)", mean_std(m["platoon-icp"]["lead"]["end_error_m"] for m in ms), "0.63"),
        ("hallway end error, graph (m)", mean_std(m["graph"]["lead"]["end_error_m"] for m in ms), "—"),
        (
            "hallway rectangle, graph (m)",
            " × ".join(mean_std(m["graph"]["rectangle"]["mapped_m"][k] for m in ms) for k in (0, 1)),
            "22.59 × 17.91 (true 21.96 × 17.86)",
        ),
    ]
