"""Commands that map: `map` (a platoon recording, a single robot's 2D log, stop-and-go 3D scans or
an MR.CLAM data set, told apart by content: datasets.open, modes.run, outputs.write) and
`optimize` (a g2o pose graph)."""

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
        help="A recording (.mcap, rosbag2 folder, .db3, .bag), a CARMEN or URG-04LX log, a folder of 3DTK "
        "scans or an MR.CLAM data set's folder.",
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
    single-robot 2D mode, a folder of 3DTK scans in the stop-and-go 3D mode, an MR.CLAM data set
    by cooperative localisation. A platoon recording is checkpointed as it goes (OUT/checkpoint,
    removed when the outputs are written): after a crash, the same command with --resume ends
    with the same outputs as a run that never stopped."""
    from .. import config as cfgmod
    from .. import datasets
    from ..formats import manifest

    data = cfgmod.read_yaml(config) if config is not None else {}
    if method is not None:
        data["method"] = method.value
    cfg = cfgmod.validate_mapping(data, str(config or "command line"))
    dataset = datasets.open(recording)
    manifest.check(out, overwrite)
    if dataset.kind is not datasets.Kind.bag:
        return _map_other(dataset, out, cfg, overwrite, as_json)
    again = " ".join(
        ["platoon-slam map", str(recording), "--out", str(out)]
        + (["--config", str(config)] if config else [])
        + (["--method", method.value] if method else [])
        + ["--resume"]
    )
    _map_platoon(dataset, out, cfg, resume, overwrite, as_json, again)


def _map_platoon(dataset, out: Path, cfg, resume: bool, overwrite: bool, as_json: bool, again: str) -> None:
    from .. import modes, outputs
    from ..formats import manifest

    checkpoints = out / manifest.CHECKPOINT
    try:
        with PhaseBars() as bars:
            mapped = modes.run(dataset, cfg, bars, checkpoints=checkpoints, resume=resume)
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
        paths = outputs.write(mapped, out, overwrite)
    manifest.drop_checkpoint(out)  # the outputs are complete: nothing to resume
    result, s = mapped.estimate, outputs.summary(mapped)
    written = {key: str(path) for key, path in paths.items()}
    emit(
        {"summary": s, "written": written},
        as_json,
        lambda: _show(f"map of {dataset.path}", _platoon_rows(result, s), out, written),
    )
    if result.recovered is not None:
        warn(f"{dataset.path} was {result.recovered}; the map holds what it kept")
    if result.stopped:
        fail(f"mapping stopped after {len(result.cycles)} cycles ({result.stopped}); the cycles before were written", 3)


def _platoon_rows(result, s: dict) -> list[tuple[str, str]]:
    rows = [("method", s["method"] + (" (6-DoF)" if s["dof"] == 6 else "")), ("cycles", str(s["cycles"]))]
    if result.recovered is not None:
        rows.append(("recording", str(result.recovered)))
    refused = (
        f" ({s['panel_refused_by_gyro']} more refused: the gyro contradicts them)" if s["panel_refused_by_gyro"] else ""
    )
    rows.append(("panel found (step 1 / step 2)", f"{s['panel_found_step1']} / {s['panel_found_step2']}{refused}"))
    if "robots" in s:
        rows.append(("robots", ", ".join(s["robots"])))
        for name, found in s["followers_behind"].items():
            rows.append((f"  {name}: panel found", f"{found['panel_found_step1']} / {found['panel_found_step2']}"))
    if s.get("robots_lost"):
        lost = ", ".join(f"{name} from cycle {cycle}" for name, cycle in s["robots_lost"].items())
        rows.append(("robots lost", f"{lost} (mapped without them from there)"))
    if s["dof"] == 6:
        rows.append(("3D registrations used", f"{s['registration3d_used']} of {s['cycles'] - 1}"))
    else:
        rows.append(("ICP results used", str(s["icp_used"])))
    if s["loop_closures"]:
        accepted = sum(lc["accepted"] for lc in s["loop_closures"])
        rows.append(("loop closures", f"{accepted} accepted of {len(s['loop_closures'])} candidates (summary.json)"))
    if s["faults_noticed"]:
        noticed = ", ".join(f"{k.replace('_', ' ')} {len(found)}" for k, found in s["faults_noticed"].items())
        rows.append(("faults noticed (cycles)", noticed))
    rows.append(("lead path", f"{s['lead_path_m']:.2f} m"))
    rows.append(("map points", str(s["map_points"])))
    rows.append(("time", f"{s['seconds_total']:.1f} s ({1000 * s['seconds_per_cycle_median']:.0f} ms per cycle)"))
    return rows


def _map_other(dataset, out: Path, cfg, overwrite: bool, as_json: bool) -> None:
    """A single robot's 2D log, a folder of 3DTK scans or an MR.CLAM data set: the mode its kind needs."""
    from .. import modes, outputs
    from ..modes.result import COOPERATIVE, SINGLE_ROBOT, STOP_AND_GO

    with PhaseBars() as bars:
        mapped = modes.run(dataset, cfg, bars)
    paths = outputs.write(mapped, out, overwrite)
    s = outputs.summary(mapped)
    written = {key: str(p) for key, p in paths.items()}
    rows_of = {SINGLE_ROBOT: _single_robot_rows, STOP_AND_GO: _stop_and_go_rows, COOPERATIVE: _cooperative_rows}
    title, rows = rows_of[mapped.mode](mapped, s)
    emit({"summary": s, "written": written}, as_json, lambda: _show(title, rows, out, written))


def _single_robot_rows(mapped, s: dict) -> tuple[str, list[tuple[str, str]]]:
    accepted = sum(lc["accepted"] for lc in s["loop_closures"])
    return f"map of {mapped.inputs.path} ({mapped.inputs.kind}, single robot)", [
        ("scans", f"{s['scans']} ({s['with_odometry']} with wheel odometry)"),
        ("ICP results used", f"{s['icp_used']} of {s['scans'] - 1}"),
        ("loop closures", f"{accepted} accepted of {len(s['loop_closures'])} candidates (summary.json)"),
        ("path", f"{s['path_m']:.1f} m"),
        ("consistency where the path returns", _revisits_cell(s["revisits"])),
        ("time", f"{s['seconds_total']:.1f} s"),
    ]


def _revisits_cell(r: dict) -> str:
    if not r["pairs"]:
        from ..mapping import scan_consistency as sc

        return f"the path never returns within {sc.NEAR_M} m and {sc.NEAR_DEG}° of itself {sc.APART_S} s later"
    logged = "" if r["log_poses"] is None else f" (the log's poses: {100 * r['log_poses']:.0f} %)"
    return f"{100 * r['ours']:.0f} % of points within {r['gate_m']} m of an earlier pass{logged}, {r['pairs']} pairs"


def _stop_and_go_rows(mapped, s: dict) -> tuple[str, list[tuple[str, str]]]:
    result = mapped.estimate
    rows = [
        ("scans", f"{s['scans']} ({s['points_read']:,} points)"),
        ("registrations used", f"{s['registrations_used']} of {s['scans'] - 1}"),
        ("loop closures", f"{len(result.closures)} kept in 3D of {result.candidates} judged in the plane"),
    ]
    for figures, what in ((s["consistency"], "the previous scan's"), (s["revisits"], "an earlier pass's")):
        for name, c in figures.items():
            rows.append((f"consistency with {what} surface, {name} poses", _consistency_cell(c)))
    rows.append(("revisits scored", f"{len(s['revisit_pairs'])} scans with an earlier pass within reach"))
    rows.append(("time", f"{s['seconds_total']:.1f} s"))
    return f"map of {mapped.dataset.path} (3DTK, stop and go)", rows


def _consistency_cell(c: dict) -> str:
    if c["median_residual_m"] is None:
        return "no scans to compare"
    median, share = c["median_residual_m"], 100 * c["matched_fraction"]
    return f"median residual {median:.3f} m, {share:.0f} % of points within consistency_gate_m"


def _cooperative_rows(mapped, s: dict) -> tuple[str, list[tuple[str, str]]]:
    rows = [
        ("robots", f"{s['robots']} ({s['ticks']:,} poses each)"),
        ("measurements used", f"{s['measurements_used']:,}"),
    ]
    for e in s["rms_error_against_vicon"]:
        rows.append((f"robot {e['robot']} against Vicon (RMS)", f"{e['position_m']:.2f} m, {e['heading_deg']:.1f}°"))
    rows.append(("time", f"{s['seconds_total']:.1f} s"))
    return f"{mapped.dataset.path} (MR.CLAM, cooperative localisation)", rows


def _show(title: str, rows: list[tuple[str, str]], out: Path, written: dict) -> None:
    t = Table(title=title, show_header=False)
    for row in rows:
        t.add_row(*row)
    stdout.print(t)
    stdout.print(f"outputs in {out}: " + ", ".join(Path(p).name for p in written.values()), highlight=False)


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
