"""Commands that run the paper's experiments: experiment, report, demo."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from .app import JSON, PhaseBars, app, emit, errors, note, status, stdout


@app.command()
@errors
def experiment(
    name: str = typer.Argument(..., help="hallway, sandpit, error-growth, lava-tube, or all."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the recordings, results, figures and report."),
    seeds: Optional[int] = typer.Option(None, "--seeds", min=1, help="Seeds 0..N-1 (default: the experiment's own)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Seeds run in parallel in this many processes."),
    fresh: bool = typer.Option(False, "--fresh", help="Simulate again even where a seed's recording is kept."),
    config: Optional[Path] = typer.Option(
        None, "--config", "-c", help="YAML merged into every seed's simulation (e.g. configs/paper.yaml)."
    ),
    mapping: Optional[Path] = typer.Option(
        None,
        "--mapping",
        "-m",
        help="YAML merged into every method's mapping configuration (e.g. configs/paper-mapping.yaml).",
    ),
    as_json: bool = JSON,
):
    """Run one of the paper's experiments (Sec. 4) and write its report (report.md, report.html)."""
    import time

    from .. import experiments
    from ..config import read_yaml
    from ..formats import atomic

    overrides = read_yaml(config) if config else {}
    mapping_overrides = read_yaml(mapping) if mapping else {}
    started = time.perf_counter()
    todo = experiments.names() if name == "all" else [name]
    for item in todo:
        experiments.get(item)  # an unknown name fails before anything runs
    atomic.make_folder(out)
    reports = {}
    for item in todo:
        folder = out / item if name == "all" else out
        count = seeds or experiments.get(item).SEEDS
        md, page = run_experiment(item, folder, count, workers, fresh, overrides, mapping_overrides)
        reports[item] = {"markdown": str(md), "html": str(page)}
        if not as_json:
            stdout.print(f"{item}: report {md} and {page}", highlight=False)
    if name == "all":
        md, _ = experiments.write_index(out, todo)
        reports["index"] = {"markdown": str(md)}
        if not as_json:
            stdout.print(f"all experiments: {md} ({time.perf_counter() - started:.0f} s)", highlight=False)
    if as_json:
        emit({"reports": reports, "seconds": time.perf_counter() - started}, True, lambda: None)


def run_experiment(
    name: str,
    folder: Path,
    seeds: int,
    workers: int = 2,
    fresh: bool = False,
    overrides: Optional[dict] = None,
    mapping: Optional[dict] = None,
) -> tuple[Path, Path]:
    """experiments.run with a bar over the seeds and, where they run in this process, the step."""
    from .. import experiments

    done = [0]
    stage = [""]
    with PhaseBars() as bars:

        def finished(seed: int) -> None:
            done[0] += 1
            bars(f"{name}: seeds", done[0], seeds, stage[0])

        def staged(text: str) -> None:
            stage[0] = text
            bars(f"{name}: seeds", done[0], seeds, text)

        bars(f"{name}: seeds", 0, seeds)
        return experiments.run(
            name,
            folder,
            list(range(seeds)),
            workers,
            fresh,
            overrides,
            on_seed=finished,
            mapping=mapping,
            on_stage=staged,
        )


@app.command()
@errors
def report(folder: Path = typer.Argument(..., help="A folder `platoon-slam experiment` wrote."), as_json: bool = JSON):
    """Rebuild an experiment's report.md and report.html from its saved results."""
    from .. import experiments

    with status("writing the report"):
        md, page = experiments.write_report(folder)
    emit(
        {"markdown": str(md), "html": str(page)},
        as_json,
        lambda: stdout.print(f"report: {md} and {page}", highlight=False),
    )


@app.command()
@errors
def demo(out: Path = typer.Option(Path("outputs/demo"), "--out", "-o", help="Folder for the demo's files.")):
    """Simulate the default 32 m lava tube, map it (paper methods and the graph), evaluate, mesh it,
    and write the report and the 3D viewer page."""
    import json

    from .. import experiments
    from ..formats import atomic

    atomic.make_folder(out)
    note("the default lava tube: simulating it, mapping it three ways, evaluating and meshing (about a minute)")
    md, page = run_experiment("lava-tube", out, 1, workers=1)
    saved = json.loads((out / experiments.RESULTS).read_text())["results"][0]["methods"]
    table = Table(title="the default 32 m lava tube, seed 0 (true centreline 32.03 m; the paper mapped 30.97 of 32 m)")
    for col in ("method", "tube length", "vs same scans at true poses", "end error", "map to true surface (median)"):
        table.add_column(col, justify="right")
    for method, m in saved.items():
        t = m["tube_length"]
        table.add_row(
            method,
            f"{t['mapped_m']:.2f} m",
            f"{t['error_vs_reference_m']:+.2f} m",
            f"{m['lead']['end_error_m']:.2f} m",
            f"{m['map']['median_m']:.3f} m",
        )
    stdout.print(table)
    seed = out / "seed_0" / "graph"
    stdout.print(f"report: {md} (and {page.name}, self-contained)", highlight=False)
    stdout.print(
        f"look around and measure: {seed / 'view.html'} (open it in a browser; works offline)", highlight=False
    )
    stdout.print(
        f"map, trajectories, mesh, cross-sections: {seed}; the recording: {experiments.recording_path(out, 0)}",
        highlight=False,
    )
