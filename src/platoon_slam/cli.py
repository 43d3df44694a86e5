"""The `platoon-slam` command: thin adapters over library functions.

Library errors become one-line messages and exit code 2 here, in one place; imports of the
heavy modules happen inside the commands so that `--help` is instant.
"""

from __future__ import annotations

import functools
import logging
import shutil
from enum import Enum
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Multi-robot platoon mapping of lava tubes: simulate, map, evaluate, inspect recordings.")
world_app = typer.Typer(no_args_is_help=True, help="Worlds: export their ground truth.")
config_app = typer.Typer(no_args_is_help=True, help="Configuration files.")
app.add_typer(world_app, name="world")
app.add_typer(config_app, name="config")
console = Console()
err_console = Console(stderr=True, soft_wrap=True)


class WorldType(str, Enum):
    lava_tube = "lava-tube"
    hallway = "hallway"
    sandpit = "sandpit"
    mesh = "mesh"


def _errors(fn):
    """Turn library errors into `error: ...` on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .errors import PlatoonSlamError

        try:
            return fn(*args, **kwargs)
        except PlatoonSlamError as err:
            err_console.print(f"[bold red]error:[/] {err}", highlight=False)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err_console.print("interrupted; nothing was written")
            raise typer.Exit(130) from None

    return wrapper


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress details.")):
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def _build_config(world: WorldType, config_file: Optional[Path], overrides: dict):
    """Defaults, then the YAML file, then command-line options; the argument names the world."""
    from . import config as cfgmod
    from .errors import ConfigError

    data = cfgmod.read_yaml(config_file) if config_file is not None else {}
    section = data.setdefault("world", {})
    if not isinstance(section, dict):
        raise ConfigError(f"{config_file}: 'world' must be a mapping")
    if section.setdefault("type", world.value) != world.value:
        raise ConfigError(f"{config_file}: world.type is '{section['type']}' but the command asks for '{world.value}'")
    return cfgmod.validate(cfgmod.merge(data, overrides), str(config_file or "command line"))


def _overrides(seed, length, cycles, robots, mesh, lead_step) -> dict:
    out: dict = {"world": {}, "platoon": {}}
    if seed is not None:
        out["seed"] = seed
    if length is not None:
        out["world"]["length"] = length
    if mesh is not None:
        out["world"]["path"] = str(mesh)
    if cycles is not None:
        out["platoon"]["cycles"] = cycles
    if robots is not None:
        out["platoon"]["robots"] = robots
    if lead_step is not None:
        out["platoon"]["lead_step"] = lead_step
    return out


SEED = typer.Option(None, "--seed", help="Seed of the run (world and noise); default 0.")
CONFIG = typer.Option(None, "--config", "-c", exists=False, help="YAML configuration (see `config dump`).")
LENGTH = typer.Option(None, "--length", help="Lava tube length in metres.")
MESH = typer.Option(None, "--mesh", help="Mesh file (PLY/OBJ/STL) for the `mesh` world.")


@app.command()
@_errors
def simulate(
    world: WorldType = typer.Argument(..., help="lava-tube, hallway, sandpit or mesh."),
    out: Path = typer.Option(Path("recording.mcap"), "--out", "-o", help="Output .mcap file (or a folder for a rosbag2 directory)."),
    seed: Optional[int] = SEED,
    config: Optional[Path] = CONFIG,
    length: Optional[float] = LENGTH,
    cycles: Optional[int] = typer.Option(None, "--cycles", help="Stop after this many platoon cycles."),
    robots: Optional[int] = typer.Option(None, "--robots", help="Robots in the platoon (default 2)."),
    lead_step: Optional[float] = typer.Option(None, "--lead-step", help="Lead step per cycle (m)."),
    mesh: Optional[Path] = MESH,
):
    """Simulate the platoon procedure in a world and record a ROS 2 bag (MCAP)."""
    cfg = _build_config(world, config, _overrides(seed, length, cycles, robots, mesh, lead_step))
    result = _simulate_with_progress(cfg, out)
    _print_simulation(result)


def _simulate_with_progress(cfg, out: Path):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    from .simulation.run import planned_cycles
    from .simulation.run import simulate as run_simulation
    from .simulation.worlds import build_world

    with console.status(f"generating world '{cfg.world.type}'"):
        world = build_world(cfg.world, cfg.world_seed)
    total = planned_cycles(world, cfg)
    columns = (TextColumn("simulating"), BarColumn(), MofNCompleteColumn(), TextColumn("lead 3D scans"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("cycles", total=total)
        return run_simulation(cfg, out, world=world, on_cycle=lambda c: progress.update(task, completed=c + 1))


def _print_simulation(result) -> None:
    table = Table(title=f"recording {result.path}", show_header=False)
    table.add_row("world", f"{result.world.name} ({result.world.length:.2f} m path)")
    table.add_row("lead 3D scans", str(result.cycles))
    table.add_row("messages", str(sum(result.messages.values())))
    table.add_row("simulated time", f"{result.duration_s:.1f} s")
    table.add_row("wall time", f"{result.wall_time_s:.1f} s")
    violations = result.violations
    table.add_row("panel scans outside limits", f"{len(violations)} of {len(result.platoon_log)}")
    console.print(table)


class Method(str, Enum):
    odometry = "odometry"
    platoon = "platoon"
    platoon_icp = "platoon-icp"
    graph = "graph"


@app.command("map")
@_errors
def map_command(
    recording: Path = typer.Argument(..., help="A recording (.mcap, rosbag2 folder, .db3, .bag), a CARMEN or URG-04LX log, or a folder of 3DTK scans."),
    out: Path = typer.Option(Path("map_output"), "--out", "-o", help="Output folder."),
    method: Optional[Method] = typer.Option(None, "--method", "-m", help="odometry, platoon (Eqs. 1-4), platoon-icp (the paper's full method) or graph (fused in a factor graph, beyond the paper; the default)."),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML mapping configuration (see `config dump --mapping`)."),
    resume: bool = typer.Option(False, "--resume", help="Carry on from the checkpoint a stopped run left in OUT/checkpoint."),
):
    """Map a recording: trajectories (TUM, MCAP), 3D map (PLY, PCD), graph (g2o), config and
    summary. A CARMEN or URG-04LX log (recognised by content) is mapped in the single-robot 2D
    mode. A platoon recording is checkpointed as it goes (OUT/checkpoint, removed when the
    outputs are written): after a crash, the same command with --resume ends with the same
    outputs as a run that never stopped."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from . import config as cfgmod
    from .datasets import Recording
    from .io.outputs import write_outputs
    from .pipeline import map_recording
    from .single_robot import read_log

    data = cfgmod.read_yaml(config) if config is not None else {}
    if recording.is_dir() and any(recording.glob("scan*.pose")):
        return _map_stop_and_go(recording, out)
    if recording.is_file() and recording.suffix not in (".mcap", ".bag", ".db3"):
        single = cfgmod.validate_mapping(data, str(config or "command line")).single_robot
        with console.status(f"reading {recording}"):
            scan_log = read_log(recording, single)
        if scan_log is not None:
            return _map_single_robot(scan_log, out, single)
    if method is not None:
        data["method"] = method.value
    cfg = cfgmod.validate_mapping(data, str(config or "command line"))
    # Progress through the recording's time: its span is in the summary, while counting the
    # cycles first meant reading the whole recording once more (9 s of a 1 km tube's 60).
    with Recording(recording) as rec:
        start, span = rec.start_time, max(rec.end_time - rec.start_time, 1e-9)
    columns = (TextColumn(f"mapping ({cfg.method})"), BarColumn(),
               TextColumn("{task.fields[cycles]} cycles, {task.completed:.0f} of {task.total:.0f} s recorded"),
               TimeElapsedColumn())
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("cycles", total=span, cycles=0)
        result = map_recording(recording, cfg, on_cycle=lambda c: progress.update(
            task, completed=min(c.stamp - start, span), cycles=c.index + 1), checkpoints=out / "checkpoint", resume=resume)
        progress.update(task, completed=span)
    paths = write_outputs(result, out)
    shutil.rmtree(out / "checkpoint", ignore_errors=True)  # the outputs are complete: nothing to resume
    from .io.outputs import summary as summarize_run

    s = summarize_run(result)
    table = Table(title=f"map of {recording}", show_header=False)
    table.add_row("method", s["method"] + (" (6-DoF)" if s["dof"] == 6 else ""))
    table.add_row("cycles", str(s["cycles"]))
    refused = f" ({s['panel_refused_by_gyro']} more refused: the gyro contradicts them)" if s["panel_refused_by_gyro"] else ""
    table.add_row("panel found (step 1 / step 2)", f"{s['panel_found_step1']} / {s['panel_found_step2']}{refused}")
    if s["dof"] == 6:
        table.add_row("3D registrations used", f"{s['registration3d_used']} of {s['cycles'] - 1}")
    else:
        table.add_row("ICP results used", str(s["icp_used"]))
    if s["loop_closures"]:
        accepted = sum(lc["accepted"] for lc in s["loop_closures"])
        table.add_row("loop closures", f"{accepted} accepted of {len(s['loop_closures'])} candidates (summary.json)")
    if s["faults_noticed"]:
        table.add_row("faults noticed (cycles)", ", ".join(f"{kind.replace('_', ' ')} {len(found)}"
                                                            for kind, found in s["faults_noticed"].items()))
    table.add_row("lead path", f"{s['lead_path_m']:.2f} m")
    table.add_row("map points", str(s["map_points"]))
    table.add_row("time", f"{s['seconds_total']:.1f} s ({1000 * s['seconds_per_cycle_median']:.0f} ms per cycle)")
    console.print(table)
    console.print(f"outputs in {out}: " + ", ".join(p.name for p in paths.values()))
    if result.stopped:
        err_console.print(f"[bold red]error:[/] mapping stopped after {len(result.cycles)} cycles ({result.stopped}); "
                          "the cycles before were written", highlight=False)
        raise typer.Exit(3)


def _map_stop_and_go(folder: Path, out: Path) -> None:
    """A folder of 3DTK scans (scanNNN.3d/.asc with .pose): the stop-and-go 3D mode."""
    import numpy as np
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .datasets import threedtk
    from .io import pointcloud, tum
    from .stop_and_go import map_scans

    scans = threedtk.scans(folder)
    columns = (TextColumn("registering 3DTK scans (stop and go, 6-DoF)"), BarColumn(), MofNCompleteColumn(),
               TextColumn("scans"), TimeElapsedColumn())
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("scans", total=len(scans))
        result = map_scans(scans, on_scan=lambda k: progress.update(task, completed=k + 1))
    out.mkdir(parents=True, exist_ok=True)
    stamps = np.array([s.index for s in scans], float)  # 3DTK scans have no time: their numbers
    tum.write(out / "scanner.tum", stamps, result.poses)
    tum.write(out / "initial.tum", stamps, result.initial)
    pointcloud.write_ply(out / "map.ply", result.cloud)
    pointcloud.write_pcd(out / "map.pcd", result.cloud)
    table = Table(title=f"map of {folder} (3DTK, stop and go)", show_header=False)
    table.add_row("scans", f"{len(scans)} ({result.points:,} points)")
    table.add_row("registrations used", f"{result.used} of {len(scans) - 1}")
    for name, (median, matched) in result.consistency.items():
        table.add_row(f"consistency, {name} poses", f"median residual {median:.3f} m, {100 * matched:.0f} % of points on the previous scan's surface")
    table.add_row("time", f"{result.seconds:.1f} s")
    console.print(table)
    console.print(f"outputs in {out}: scanner.tum, initial.tum, map.ply, map.pcd")


def _map_single_robot(scan_log, out: Path, cfg) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .single_robot import map_scans, summary, write_outputs

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("scans"), TimeElapsedColumn())
    with Progress(*columns, console=console) as progress:
        task = progress.add_task(f"registering a {scan_log.kind} log's scans", total=len(scan_log.scans), completed=1)

        def on_scan(k: int) -> None:  # then the loop-closure passes, which take longer on big logs
            progress.update(task, completed=k + 1, description="closing loops" if k == len(scan_log.scans) - 1 else None)

        result = map_scans(scan_log.scans, scan_log.odometry, scan_log.stamps, cfg, on_scan=on_scan,
                           calibrate=scan_log.nominal_odometry)
    paths = write_outputs(result, scan_log, out)
    s = summary(result, scan_log)
    table = Table(title=f"map of {scan_log.path} ({scan_log.kind}, single robot)", show_header=False)
    table.add_row("scans", f"{s['scans']} ({s['with_odometry']} with wheel odometry)")
    table.add_row("ICP results used", f"{s['icp_used']} of {s['scans'] - 1}")
    accepted = sum(lc["accepted"] for lc in s["loop_closures"])
    table.add_row("loop closures", f"{accepted} accepted of {len(s['loop_closures'])} candidates (summary.json)")
    table.add_row("path", f"{s['path_m']:.1f} m")
    table.add_row("time", f"{s['seconds_total']:.1f} s")
    console.print(table)
    console.print(f"outputs in {out}: " + ", ".join(p.name for p in paths.values()))


@app.command()
@_errors
def evaluate(
    recording: Path = typer.Argument(..., help="The recording that was mapped (with ground truth)."),
    output: Path = typer.Argument(..., help="The folder `platoon-slam map` wrote."),
):
    """Compare a map's trajectories and points with the recording's ground truth."""
    from .evaluation.report import evaluate as run_evaluation

    with console.status("evaluating"):
        report = run_evaluation(recording, output)
    table = Table(title=f"{output} against ground truth")
    for col in ("robot", "end error", "ATE RMSE", "RPE/1 m RMSE", "path est / true"):
        table.add_column(col, justify="right")
    for robot in ("lead", "follower"):
        r = report[robot]
        table.add_row(robot, f"{r['end_error_m']:.3f} m ({r['end_error_percent']:.1f} %)", f"{r['ate_rmse_m']:.3f} m",
                      f"{r['rpe_1m_rmse_m']:.3f} m", f"{r['path_m']:.2f} / {r['true_path_m']:.2f} m")
    console.print(table)
    if "map" in report:
        m = report["map"]
        console.print(f"map to true surface: mean {m['mean_m']:.3f} m, median {m['median_m']:.3f} m, "
                      f"95th percentile {m['p95_m']:.3f} m over {m['points']} points")
    if "mesh" in report:
        m = report["mesh"]
        console.print(f"mesh to true surface: median {m['median_m']:.3f} m, 95th percentile {m['p95_m']:.3f} m over its "
                      f"{m['on_mapped_surface']:.0%} of vertices on mapped surface ({'watertight' if m['watertight'] else 'open'})")
    if "rectangle" in report:
        r = report["rectangle"]
        console.print(f"hallway rectangle from the map: {r['mapped_m'][0]:.3f} x {r['mapped_m'][1]:.3f} m "
                      f"(true {r['true_m'][0]:.2f} x {r['true_m'][1]:.2f} m; the paper mapped 22.59 x 17.91 m)")
    if "tube_length" in report:
        t = report["tube_length"]
        console.print(f"tube length from the map: {t['mapped_m']:.2f} m (true {t['true_m']:.2f} m, error {t['error_m']:+.2f} m; "
                      f"{t['reference_m']:.2f} m on the same scans at the true poses, error {t['error_vs_reference_m']:+.2f} m)")
    console.print(f"written to {output / 'evaluation.json'}")


@app.command()
@_errors
def experiment(
    name: str = typer.Argument(..., help="hallway, sandpit, error-growth, lava-tube, or all."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the recordings, results, figures and report."),
    seeds: Optional[int] = typer.Option(None, "--seeds", min=1, help="Seeds 0..N-1 (default: the experiment's own)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Seeds run in parallel in this many processes."),
    fresh: bool = typer.Option(False, "--fresh", help="Simulate again even where a seed's recording is kept."),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML merged into every seed's simulation (e.g. configs/paper.yaml)."),
    mapping: Optional[Path] = typer.Option(None, "--mapping", "-m", help="YAML merged into every method's mapping configuration (e.g. configs/paper-mapping.yaml)."),
):
    """Run one of the paper's experiments (Sec. 4) and write its report (report.md, report.html)."""
    import time

    from . import experiments
    from .config import read_yaml

    overrides = read_yaml(config) if config else {}
    mapping_overrides = read_yaml(mapping) if mapping else {}
    started = time.perf_counter()
    todo = experiments.names() if name == "all" else [name]
    for item in todo:
        experiments.get(item)  # an unknown name fails before anything runs
    for item in todo:
        folder = out / item if name == "all" else out
        count = seeds or experiments.get(item).SEEDS
        md, page = _run_experiment(item, folder, count, workers, fresh, overrides, mapping_overrides)
        console.print(f"{item}: report {md} and {page}")
    if name == "all":
        md, _ = experiments.write_index(out, todo)
        console.print(f"all experiments: {md} ({time.perf_counter() - started:.0f} s)")


def _run_experiment(name: str, folder: Path, seeds: int, workers: int = 2, fresh: bool = False,
                    overrides: Optional[dict] = None, mapping: Optional[dict] = None) -> tuple[Path, Path]:
    """experiments.run with a bar over the seeds and, where they run in this process, the step."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from . import experiments

    with Progress(TextColumn(name), BarColumn(), MofNCompleteColumn(), TextColumn("seeds"), TimeElapsedColumn(),
                  TextColumn("{task.fields[stage]}"), console=console) as bar:
        task = bar.add_task(name, total=seeds, stage="")
        return experiments.run(name, folder, list(range(seeds)), workers, fresh, overrides,
                               on_seed=lambda seed: bar.advance(task), mapping=mapping,
                               on_stage=lambda text: bar.update(task, stage=text))


@app.command()
@_errors
def report(folder: Path = typer.Argument(..., help="A folder `platoon-slam experiment` wrote.")):
    """Rebuild an experiment's report.md and report.html from its saved results."""
    from . import experiments

    with console.status("writing the report"):
        md, page = experiments.write_report(folder)
    console.print(f"report: {md} and {page}")


@app.command()
@_errors
def mesh(output: Path = typer.Argument(..., help="The folder `platoon-slam map` wrote.")):
    """The tube's surface mesh (PLY, OBJ, STL) and its cross-section profile (CSV, PNG) from a map."""
    from .io.outputs import write_mesh_outputs

    with console.status("meshing the map"):
        paths = write_mesh_outputs(output)
    console.print(f"written to {output}: " + ", ".join(p.name for p in paths.values()))


@app.command()
@_errors
def export(
    output: Path = typer.Argument(..., help="The folder `platoon-slam map` wrote."),
    voxel: float = typer.Option(0.1, "--voxel", min=0.01, help="Occupancy voxel and floor-plan cell (m)."),
):
    """Write the map in other tools' formats: LAS/LAZ, ASCII PLY, KITTI, map_server PGM+YAML,
    OctoMap .bt, and an MCAP (cloud, paths, floor plan) for Foxglove."""
    from .io.export import write_export_outputs

    with console.status("tracing the beams for the occupancy maps, writing"):
        paths = write_export_outputs(output, voxel)
    for key, path in paths.items():
        console.print(f"{key:>18}: {path}")


@app.command()
@_errors
def view(
    output: Path = typer.Argument(..., help="The folder `platoon-slam map` wrote."),
    page: Optional[Path] = typer.Option(None, "--out", "-o", help="Page to write (default: view.html in the folder)."),
    budget: int = typer.Option(1_500_000, "--points", min=1000, help="Most points to put in the page (decimated beyond)."),
    open_page: bool = typer.Option(False, "--open", help="Open the page in the default browser."),
):
    """Write a self-contained HTML page to look around the map: orbit, pan, zoom, measure."""
    from .viewer import write_viewer

    with console.status("writing the viewer page"):
        path = write_viewer(output, page, budget)
    console.print(f"viewer page: {path} ({path.stat().st_size / 1e6:.1f} MB; works offline)")
    if open_page:
        import webbrowser

        webbrowser.open(path.resolve().as_uri())


class G2oWeights(str, Enum):
    file = "file"
    sesync = "sesync"


class G2oStart(str, Enum):
    file = "file"
    odometry = "odometry"
    chordal = "chordal"


@app.command()
@_errors
def optimize(
    graph_file: Path = typer.Argument(..., help="A g2o pose graph (EDGE_SE2 or EDGE_SE3:QUAT; vertices optional)."),
    out: Path = typer.Option(..., "--out", "-o", help="Where to write the optimised graph (g2o)."),
    weights: G2oWeights = typer.Option(G2oWeights.file, "--weights", help="Weigh the edges as the file says (g2o's "
                                       "chi-squared) or as SE-Sync's objective does (to compare with its optima)."),
    start: G2oStart = typer.Option(G2oStart.file, "--start", help="Start from the file's vertices (else the chained "
                                   "odometry), the chained odometry edges, or GTSAM's chordal relaxation."),
    iterations: int = typer.Option(200, "--iterations", min=1, help="Levenberg-Marquardt iterations at most."),
):
    """Optimise a g2o pose graph with the mapping's back-end (GTSAM) and write the solved graph."""
    from .datasets import g2o
    from .graph import pose_graph

    with console.status(f"reading {graph_file}"):
        graph = g2o.read(graph_file)
    before = graph.poses
    with console.status(f"optimising {len(graph.poses)} poses, {len(graph.edges)} edges"):
        solution = pose_graph.optimize(graph, weights.value, start.value, iterations)
    g2o.write(out, graph, solution.poses)
    table = Table(title=f"{graph_file.name}: {graph.dim}D, {len(solution.poses)} poses, {len(graph.edges)} edges")
    for col in ("", "g2o chi-squared", "SE-Sync objective"):
        table.add_column(col, justify="right")
    if set(before) >= set(solution.poses):
        table.add_row("the file's vertices", f"{pose_graph.g2o_chi2(graph, before):.6g}",
                      f"{pose_graph.sesync_objective(graph, before):.6g}")
    table.add_row(f"optimised ({solution.iterations} iterations, {solution.seconds:.2f} s)",
                  f"{pose_graph.g2o_chi2(graph, solution.poses):.6g}",
                  f"{pose_graph.sesync_objective(graph, solution.poses):.6g}")
    console.print(table)
    if graph.skipped:
        console.print("lines skipped (not poses or pose edges): " + ", ".join(f"{k} {v}" for k, v in graph.skipped.items()))
    console.print(f"written: {out}")


@app.command()
@_errors
def info(
    recording: Path = typer.Argument(..., help="A .mcap, .db3 or .bag file, or a rosbag2 folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
):
    """Summarise a recording: topics, counts, duration, path lengths."""
    import json

    from .datasets.rosbag import summarize

    summary = summarize(recording)
    if as_json:
        console.print_json(json.dumps(summary))
        return
    _print_summary(summary)


def _print_summary(summary: dict) -> None:
    table = Table(title=f"{summary['path']}")
    table.add_column("topic")
    table.add_column("type")
    table.add_column("messages", justify="right")
    for t in summary["topics"]:
        table.add_row(t["name"], t["msgtype"], str(t["count"]))
    console.print(table)
    facts = Table(show_header=False)
    facts.add_row("duration", f"{summary['duration_s']:.1f} s")
    facts.add_row("platoon cycles", str(summary["cycles"]))
    for robot, length in summary["odometry_path_m"].items():
        facts.add_row(f"{robot} path (wheel odometry)", f"{length:.2f} m")
    gt = summary.get("ground_truth")
    if gt:
        if gt["world"]:
            facts.add_row("world (ground truth)", f"{gt['world']['name']}, centreline {gt['world']['length_m']:.2f} m")
        for robot, length in gt["path_m"].items():
            facts.add_row(f"{robot} path (ground truth)", f"{length:.2f} m")
        facts.add_row("panel scans outside limits (ground truth)", f"{gt['panel_scans_outside_limits']} of {gt['panel_scans']}")
    console.print(facts)


@world_app.command("export")
@_errors
def world_export(
    world: WorldType = typer.Argument(...),
    out: Path = typer.Option(Path("world"), "--out", "-o", help="Output folder."),
    seed: Optional[int] = SEED,
    config: Optional[Path] = CONFIG,
    length: Optional[float] = LENGTH,
    mesh: Optional[Path] = MESH,
):
    """Write a world's ground truth: mesh (PLY), centreline (CSV), world.json (length, spec)."""
    from .simulation.worlds import build_world

    cfg = _build_config(world, config, _overrides(seed, length, None, None, mesh, None))
    with console.status("generating world"):
        w = build_world(cfg.world, cfg.world_seed)
    paths = w.export(out)
    console.print(f"{w.name}: centreline {w.length:.2f} m, {len(w.mesh.faces)} triangles")
    for kind, path in paths.items():
        console.print(f"  {kind}: {path}")


@app.command()
@_errors
def calibrate(
    out: Path = typer.Option(Path("panel_error.yaml"), "--out", "-o", help="Mapping configuration to write (use with map --config)."),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="Simulation profile (YAML) whose laser and panel to calibrate."),
    placements: int = typer.Option(10, "--placements", help="Placements of the follower per grid position (49 positions)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sand pit and the placements."),
):
    """Calibrate the panel error model in the simulated sand pit (paper Sec. 4.2), for the graph."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from .simulation import calibration

    cfg = _build_config(WorldType.sandpit, config, {})
    total = len(calibration.SEPARATIONS) * len(calibration.BEARINGS) * placements
    with Progress(TextColumn("sand pit"), BarColumn(), MofNCompleteColumn(), TextColumn("placements"), console=console) as bar:
        task = bar.add_task("placements", total=total)
        rows = calibration.sand_pit_errors(cfg, placements, seed, progress=lambda: bar.advance(task))
    model = calibration.fit_panel_error(rows)
    command = f"platoon-slam calibrate --placements {placements} --seed {seed}" + (f" --config {config}" if config else "")
    calibration.write_model(out, model, f"`{command}`")
    table = Table(title="panel measurement error in the sand pit", show_header=True)
    for col in ("region", "found", "position RMS", "heading RMS"):
        table.add_column(col)
    regions = calibration.region_errors(rows)
    for label, region in (("< 2.5 m and < 30°", "near"), ("all", "all")):
        r = regions[region]
        table.add_row(label, f"{r['found']:.0%}", f"{r['position_rms_m']:.4f} m", f"{r['heading_rms_deg']:.2f}°")
    console.print(table)
    console.print(f"model written to {out} (platoon-slam map RECORDING --config {out})")


@config_app.command("dump")
@_errors
def config_dump(
    world: WorldType = typer.Option(WorldType.lava_tube, "--world", help="World section to show."),
    mapping: bool = typer.Option(False, "--mapping", help="The mapping configuration instead of the simulation's."),
):
    """Print the full default configuration as YAML (edit it and pass it with --config)."""
    from . import config as cfgmod

    if mapping:
        typer.echo(cfgmod.dump(cfgmod.MappingConfig()), nl=False)
        return
    data = {"world": {"type": world.value}}
    if world is WorldType.mesh:
        data["world"]["path"] = "my_cave.ply"
    typer.echo(cfgmod.dump(cfgmod.validate(data)), nl=False)


@app.command()
@_errors
def demo(out: Path = typer.Option(Path("outputs/demo"), "--out", "-o", help="Folder for the demo's files.")):
    """Simulate the default 32 m lava tube, map it (paper methods and the graph), evaluate, mesh it,
    and write the report and the 3D viewer page."""
    import json

    from . import experiments

    console.print("the default lava tube: simulating it, mapping it three ways, evaluating and meshing (about a minute)")
    md, page = _run_experiment("lava-tube", out, 1, workers=1)
    saved = json.loads((out / experiments.RESULTS).read_text())["results"][0]["methods"]
    table = Table(title="the default 32 m lava tube, seed 0 (true centreline 32.03 m; the paper mapped 30.97 of 32 m)")
    for col in ("method", "tube length", "vs same scans at true poses", "end error", "map to true surface (median)"):
        table.add_column(col, justify="right")
    for name, m in saved.items():
        t = m["tube_length"]
        table.add_row(name, f"{t['mapped_m']:.2f} m", f"{t['error_vs_reference_m']:+.2f} m",
                      f"{m['lead']['end_error_m']:.2f} m", f"{m['map']['median_m']:.3f} m")
    console.print(table)
    seed = out / "seed_0" / "graph"
    console.print(f"report: {md} (and {page.name}, self-contained)")
    console.print(f"look around and measure: {seed / 'view.html'} (open it in a browser; works offline)")
    console.print(f"map, trajectories, mesh, cross-sections: {seed}; the recording: {experiments.recording_path(out, 0)}")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
