"""Commands that map: `map` (a platoon recording, a single robot's 2D log, or stop-and-go 3D
scans, told apart by content) and `optimize` (a g2o pose graph)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from .app import JSON, Interrupted, PhaseBars, app, emit, errors, fail, status, stdout, warn


class Method(str, Enum):
    odometry = "odometry"
    platoon = "platoon"
    platoon_icp = "platoon-icp"
    graph = "graph"


@app.command("map")
@errors
def map_command(
    recording: Path = typer.Argument(
        ...,
        help="A recording (.mcap, rosbag2 folder, .db3, .bag), a CARMEN or URG-04LX log, or a folder of 3DTK scans.",
    ),
    out: Path = typer.Option(Path("map_output"), "--out", "-o", help="Output folder."),
    method: Optional[Method] = typer.Option(
        None,
        "--method",
        "-m",
        help="odometry, platoon (Eqs. 1-4), platoon-icp (the paper's full method) or graph "
        "(fused in a factor graph, beyond the paper; the default).",
    ),
    config: Optional[Path] = typer.Option(
        None, "--config", "-c", help="YAML mapping configuration (see `config dump --mapping`)."
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Carry on from the checkpoint a stopped run left in OUT/checkpoint."
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Replace another run's outputs in OUT (refused without it)."
    ),
    as_json: bool = JSON,
):
    """Map a recording: trajectories (TUM, MCAP), 3D map (PLY, PCD), graph (g2o), config,
    summary and manifest. A CARMEN or URG-04LX log (recognised by content) is mapped in the
    single-robot 2D mode, a folder of 3DTK scans in the stop-and-go 3D mode. A platoon
    recording is checkpointed as it goes (OUT/checkpoint, removed when the outputs are
    written): after a crash, the same command with --resume ends with the same outputs as a
    run that never stopped."""
    from .. import config as cfgmod
    from ..datasets.formats import Kind, identify
    from ..formats import manifest

    data = cfgmod.read_yaml(config) if config is not None else {}
    if method is not None:
        data["method"] = method.value
    cfg = cfgmod.validate_mapping(data, str(config or "command line"))
    kind = identify(recording)
    manifest.check(out, overwrite)
    if kind is Kind.threedtk:
        return _map_stop_and_go(recording, out, overwrite, as_json)
    if kind in (Kind.carmen, Kind.urg04lx):
        return _map_single_robot(recording, out, cfg.single_robot, overwrite, as_json)
    again = " ".join(
        ["platoon-slam map", str(recording), "--out", str(out)]
        + (["--config", str(config)] if config else [])
        + (["--method", method.value] if method else [])
        + ["--resume"]
    )
    _map_platoon(recording, out, cfg, resume, overwrite, as_json, again)


def _map_platoon(recording: Path, out: Path, cfg, resume: bool, overwrite: bool, as_json: bool, again: str) -> None:
    from ..formats import manifest
    from ..outputs.platoon import summary as summarize_run
    from ..outputs.platoon import write_outputs
    from ..mapper import map_recording

    checkpoints = out / manifest.CHECKPOINT
    try:
        with PhaseBars() as bars:
            result = map_recording(recording, cfg, checkpoints=checkpoints, resume=resume, progress=bars)
    except KeyboardInterrupt:
        if checkpoints.is_dir():
            raise Interrupted(
                f"no outputs were written, but the checkpoint in {checkpoints} keeps the cycles "
                f"mapped so far: carry on with `{again}`"
            ) from None
        raise Interrupted(
            f"nothing was written (a checkpoint is kept every {cfg.checkpoint_every} cycles; none was due yet)"
        ) from None
    with status(f"writing the outputs to {out}"):
        paths = write_outputs(result, out, overwrite, source=str(recording))
    manifest.drop_checkpoint(out)  # the outputs are complete: nothing to resume
    s = summarize_run(result)
    written = {key: str(path) for key, path in paths.items()}

    def table() -> None:
        t = Table(title=f"map of {recording}", show_header=False)
        t.add_row("method", s["method"] + (" (6-DoF)" if s["dof"] == 6 else ""))
        t.add_row("cycles", str(s["cycles"]))
        if result.recovered is not None:
            t.add_row("recording", str(result.recovered))
        refused = (
            f" ({s['panel_refused_by_gyro']} more refused: the gyro contradicts them)"
            if s["panel_refused_by_gyro"]
            else ""
        )
        t.add_row("panel found (step 1 / step 2)", f"{s['panel_found_step1']} / {s['panel_found_step2']}{refused}")
        if s["dof"] == 6:
            t.add_row("3D registrations used", f"{s['registration3d_used']} of {s['cycles'] - 1}")
        else:
            t.add_row("ICP results used", str(s["icp_used"]))
        if s["loop_closures"]:
            accepted = sum(lc["accepted"] for lc in s["loop_closures"])
            t.add_row("loop closures", f"{accepted} accepted of {len(s['loop_closures'])} candidates (summary.json)")
        if s["faults_noticed"]:
            t.add_row(
                "faults noticed (cycles)",
                ", ".join(f"{k.replace('_', ' ')} {len(found)}" for k, found in s["faults_noticed"].items()),
            )
        t.add_row("lead path", f"{s['lead_path_m']:.2f} m")
        t.add_row("map points", str(s["map_points"]))
        t.add_row("time", f"{s['seconds_total']:.1f} s ({1000 * s['seconds_per_cycle_median']:.0f} ms per cycle)")
        stdout.print(t)
        stdout.print(f"outputs in {out}: " + ", ".join(Path(p).name for p in written.values()), highlight=False)

    emit({"summary": s, "written": written}, as_json, table)
    if result.recovered is not None:
        warn(f"{recording} was {result.recovered}; the map holds what it kept")
    if result.stopped:
        fail(f"mapping stopped after {len(result.cycles)} cycles ({result.stopped}); the cycles before were written", 3)


def _map_stop_and_go(folder: Path, out: Path, overwrite: bool, as_json: bool) -> None:
    """A folder of 3DTK scans (scanNNN.3d/.asc with .pose): the stop-and-go 3D mode."""
    from ..datasets import threedtk
    from ..modes.stop_and_go import map_scans
    from ..outputs.stop_and_go import summary, write_outputs

    scans = threedtk.scans(folder)
    with PhaseBars() as bars:
        result = map_scans(scans, progress=bars)
    paths = write_outputs(result, scans, folder, out, overwrite)
    s = summary(result, folder)
    written = {key: str(path) for key, path in paths.items()}

    def table() -> None:
        t = Table(title=f"map of {folder} (3DTK, stop and go)", show_header=False)
        t.add_row("scans", f"{s['scans']} ({s['points_read']:,} points)")
        t.add_row("registrations used", f"{s['registrations_used']} of {s['scans'] - 1}")
        t.add_row("loop closures", f"{len(result.closures)} accepted of {result.candidates} candidates")
        for name, c in s["consistency"].items():
            t.add_row(
                f"consistency, {name} poses",
                f"median residual {c['median_residual_m']:.3f} m, "
                f"{100 * c['matched_fraction']:.0f} % of points on the previous scan's surface",
            )
        t.add_row("time", f"{s['seconds_total']:.1f} s")
        stdout.print(t)
        stdout.print(f"outputs in {out}: " + ", ".join(Path(p).name for p in written.values()), highlight=False)

    emit({"summary": s, "written": written}, as_json, table)


def _map_single_robot(path: Path, out: Path, cfg, overwrite: bool, as_json: bool) -> None:
    from ..modes.single_robot import map_scans, read_log
    from ..outputs.single_robot import summary, write_outputs

    with status(f"reading {path}"):
        scan_log = read_log(path, cfg)
    assert scan_log is not None, "only a log identified as CARMEN or URG-04LX comes here"
    with PhaseBars() as bars:
        result = map_scans(
            scan_log.scans, scan_log.odometry, scan_log.stamps, cfg, progress=bars, calibrate=scan_log.nominal_odometry
        )
    paths = write_outputs(result, scan_log, out, overwrite=overwrite)
    s = summary(result, scan_log)
    written = {key: str(p) for key, p in paths.items()}

    def table() -> None:
        t = Table(title=f"map of {scan_log.path} ({scan_log.kind}, single robot)", show_header=False)
        t.add_row("scans", f"{s['scans']} ({s['with_odometry']} with wheel odometry)")
        t.add_row("ICP results used", f"{s['icp_used']} of {s['scans'] - 1}")
        accepted = sum(lc["accepted"] for lc in s["loop_closures"])
        t.add_row("loop closures", f"{accepted} accepted of {len(s['loop_closures'])} candidates (summary.json)")
        t.add_row("path", f"{s['path_m']:.1f} m")
        t.add_row("time", f"{s['seconds_total']:.1f} s")
        stdout.print(t)
        stdout.print(f"outputs in {out}: " + ", ".join(Path(p).name for p in written.values()), highlight=False)

    emit({"summary": s, "written": written}, as_json, table)


class G2oWeights(str, Enum):
    file = "file"
    sesync = "sesync"


class G2oStart(str, Enum):
    file = "file"
    odometry = "odometry"
    chordal = "chordal"


@app.command()
@errors
def optimize(
    graph_file: Path = typer.Argument(..., help="A g2o pose graph (EDGE_SE2 or EDGE_SE3:QUAT; vertices optional)."),
    out: Path = typer.Option(..., "--out", "-o", help="Where to write the optimised graph (g2o)."),
    weights: G2oWeights = typer.Option(
        G2oWeights.file,
        "--weights",
        help="Weigh the edges as the file says (g2o's "
        "chi-squared) or as SE-Sync's objective does (to compare with its optima).",
    ),
    start: G2oStart = typer.Option(
        G2oStart.file,
        "--start",
        help="Start from the file's vertices (else the chained "
        "odometry), the chained odometry edges, or GTSAM's chordal relaxation.",
    ),
    iterations: int = typer.Option(200, "--iterations", min=1, help="Levenberg-Marquardt iterations at most."),
    as_json: bool = JSON,
):
    """Optimise a g2o pose graph with the mapping's back-end (GTSAM) and write the solved graph."""
    from ..datasets import g2o
    from ..graph import pose_graph
    from ..formats import atomic

    atomic.check_writable(out)  # before the solve, which may take minutes
    with status(f"reading {graph_file}"):
        graph = g2o.read(graph_file)
    before = graph.poses
    with status(f"optimising {len(graph.poses)} poses, {len(graph.edges)} edges"):
        solution = pose_graph.optimize(graph, weights.value, start.value, iterations)
    g2o.write(out, graph, solution.poses)
    rows = _objectives(graph, before, solution)
    data = {
        "graph": str(graph_file),
        "dim": graph.dim,
        "poses": len(solution.poses),
        "edges": len(graph.edges),
        "start": start.value,
        "weights": weights.value,
        **rows,
        "skipped_lines": graph.skipped,
        "written": str(out),
    }
    emit(data, as_json, lambda: _objectives_table(graph_file, graph, len(solution.poses), rows, out))


def _objectives(graph, before: dict, solution) -> dict:
    """The g2o chi-squared and SE-Sync objective of the file's vertices (where it has them all)
    and of the optimum."""
    from ..graph import pose_graph

    rows = {}
    if set(before) >= set(solution.poses):
        rows["file"] = {
            "g2o_chi2": pose_graph.g2o_chi2(graph, before),
            "sesync_objective": pose_graph.sesync_objective(graph, before),
        }
    rows["optimised"] = {
        "g2o_chi2": pose_graph.g2o_chi2(graph, solution.poses),
        "sesync_objective": pose_graph.sesync_objective(graph, solution.poses),
        "iterations": solution.iterations,
        "seconds": solution.seconds,
    }
    return rows


def _objectives_table(graph_file: Path, graph, poses: int, rows: dict, out: Path) -> None:
    o = rows["optimised"]
    t = Table(title=f"{graph_file.name}: {graph.dim}D, {poses} poses, {len(graph.edges)} edges")
    for col in ("", "g2o chi-squared", "SE-Sync objective"):
        t.add_column(col, justify="right")
    if "file" in rows:
        t.add_row("the file's vertices", f"{rows['file']['g2o_chi2']:.6g}", f"{rows['file']['sesync_objective']:.6g}")
    t.add_row(
        f"optimised ({o['iterations']} iterations, {o['seconds']:.2f} s)",
        f"{o['g2o_chi2']:.6g}",
        f"{o['sesync_objective']:.6g}",
    )
    stdout.print(t)
    if graph.skipped:
        stdout.print(
            "lines skipped (not poses or pose edges): " + ", ".join(f"{k} {v}" for k, v in graph.skipped.items())
        )
    stdout.print(f"written: {out}", highlight=False)
