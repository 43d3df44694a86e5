"""Sec. 4.3: a Pisgah-like lava tube, 32 m, 37 lead scans. The paper's map gave the tube as
30.97 m long against 32 m by GPS; its Fig. 10 shows the ceiling from above at an angle."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..outputs import figures
from . import mean_std
from .document import Document, Figure, Heading, Paragraph, Table

TITLE = "The lava tube"
SECTION = "4.3"
SEEDS = 3
METHODS = {"platoon": {"method": "platoon"}, "platoon-icp": {"method": "platoon-icp"}, "graph": {"method": "graph"}}
PAPER = {"length_m": 30.97, "true_m": 32.0, "scans": 37}


def simulation(seed: int) -> dict:
    return {"seed": seed, "world": {"type": "lava-tube"}}  # the default tube


def run_seed(seed: int, recording: Path, folder: Path, mapping: dict, sim: dict) -> dict:
    from .mapping_runs import map_methods

    return {"methods": map_methods(recording, folder, METHODS, mapping, mesh="graph", view="graph")}


def report(doc: Document, saved: dict, folder: Path) -> None:
    from ..formats import pointcloud
    from .mapping_runs import top_views

    _length_section(doc, saved["results"])
    seed0 = folder / f"seed_{saved['seeds'][0]}"
    cloud = pointcloud.read_ply(seed0 / "graph" / "map.ply")
    fig = plt.figure(figsize=(9, 6))
    figures.isometric(
        fig.add_subplot(projection="3d"), cloud, f"seed {saved['seeds'][0]}, graph method: the tube from above"
    )
    iso = figures.save(fig, folder / "figures" / "tube_isometric")
    top = top_views(seed0, {name: name for name in METHODS}, folder / "figures" / "tube_top")
    _mesh_section(doc, saved, seed0)
    doc.add(
        Heading("The map"),
        Figure(iso, "The ceiling and walls from above at an angle, coloured by height (like the paper's Fig. 10)."),
        Figure(
            top,
            "Top views of the same recording mapped by each method, with both robots' paths; "
            "start: blue star, end: red star.",
        ),
        Paragraph(
            f"Look around in 3D and measure: `{(seed0 / 'graph' / 'view.html').relative_to(folder)}` "
            "(offline page, `platoon-slam view`)."
        ),
    )


def _length_section(doc: Document, results: list[dict]) -> None:
    rows = []
    for name in METHODS:
        per_seed = [r["methods"][name] for r in results]
        rows.append(
            [
                name,
                mean_std(m["tube_length"]["mapped_m"] for m in per_seed),
                mean_std(m["tube_length"]["error_m"] for m in per_seed),
                mean_std(m["tube_length"]["error_vs_reference_m"] for m in per_seed),
                mean_std(m["lead"]["end_error_m"] for m in per_seed),
                mean_std(m["map"]["median_m"] for m in per_seed),
                mean_std(m["map_seconds"] for m in per_seed),
            ]
        )
    true_m = results[0]["methods"]["graph"]["tube_length"]["true_m"]
    rows.append(
        [
            "the paper (platoon-icp, real tube)",
            f"{PAPER['length_m']:.2f}",
            f"{PAPER['length_m'] - PAPER['true_m']:+.2f}",
            "—",
            "—",
            "—",
            "—",
        ]
    )
    doc.add(
        Heading("Tube length"),
        Paragraph(
            f"The length is measured on the map end to end along the lead's path (`metrics.length_along_path`), "
            f"against the simulated tube's true centreline ({true_m:.2f} m) and against the same measure on "
            "the same sweeps placed at the true poses (the robots never see the tube's very ends, so a "
            "perfect estimator scores about −0.2 m on the first and 0 on the second)."
        ),
        Table(
            [
                "method",
                "length (m)",
                "error vs true (m)",
                "error vs same scans at true poses (m)",
                "end error (m)",
                "map median distance to the surface (m)",
                "map time (s)",
            ],
            rows,
        ),
    )


def _mesh_section(doc: Document, saved: dict, seed0: Path) -> None:
    results, folder = saved["results"], seed0.parent
    mesh_rows = [
        [
            str(r["seed"]),
            f"{m['vertices']}",
            f"{m['on_mapped_surface']:.0%}",
            "yes" if m["watertight"] else "no",
            f"{m['median_m']:.3f}",
            f"{m['p95_m']:.3f}",
        ]
        for r in results
        if (m := r["methods"]["graph"].get("mesh")) is not None
    ]
    sections = figures.cross_section_figure(
        np.loadtxt(seed0 / "graph" / "cross_sections.csv", delimiter=",", skiprows=1),
        folder / "figures" / "tube_sections",
    )
    doc.add(
        Heading("The mesh and the tube's cross-sections"),
        Paragraph(
            "`platoon-slam mesh` on the graph method's map: the space the laser beams crossed, meshed by "
            "marching cubes (`mapping/mesh.py`); `mesh.ply`, `mesh.obj`, `mesh.stl` and `cross_sections.csv` "
            "in each seed's `graph/` folder. Accuracy: distance of the vertices on mapped surface (the rest "
            "are the caps where the map ends) to the true surface, with the map anchored at the true start."
        ),
        Table(["seed", "vertices", "on mapped surface", "watertight", "median (m)", "95th percentile (m)"], mesh_rows),
        Figure(
            sections,
            f"Width and height of the tube along the lead's path, seed {saved['seeds'][0]} "
            "(from the mesh's sections across the path): what passability for both robots needs.",
        ),
    )


def headline(saved: dict) -> list[tuple[str, str, str]]:
    ms = [r["methods"] for r in saved["results"]]
    true_m = ms[0]["graph"]["tube_length"]["true_m"]
    paper = f"{PAPER['length_m']:.2f} of {PAPER['true_m']:.0f}"
    return [
        (
            f"tube length, after ICP (m; true {true_m:.2f})",
            mean_std(m["platoon-icp"]["tube_length"]["mapped_m"] for m in ms),
            paper,
        ),
        (
            f"tube length, graph (m; true {true_m:.2f})",
            mean_std(m["graph"]["tube_length"]["mapped_m"] for m in ms),
            "—",
        ),
    ]
