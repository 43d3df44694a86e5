"""Commands that make recordings and worlds: simulate, world export, calibrate, config dump."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from .app import JSON, PhaseBars, app, config_app, emit, errors, status, stdout, world_app


class WorldType(str, Enum):
    lava_tube = "lava-tube"
    hallway = "hallway"
    sandpit = "sandpit"
    mesh = "mesh"


SEED = typer.Option(None, "--seed", min=0, help="Seed of the run (world and noise); default 0.")
CONFIG = typer.Option(None, "--config", "-c", help="YAML configuration (see `config dump`).")
LENGTH = typer.Option(None, "--length", help="Lava tube length in metres.")
MESH = typer.Option(None, "--mesh", help="Mesh file (PLY/OBJ/STL) for the `mesh` world.")


def build_config(world: WorldType, config_file: Optional[Path], overrides: dict):
    """Defaults, then the YAML file, then command-line options; the argument names the world."""
    from .. import config as cfgmod
    from ..errors import ConfigError

    data = cfgmod.read_yaml(config_file) if config_file is not None else {}
    section = data.setdefault("world", {})
    if not isinstance(section, dict):
        raise ConfigError(f"{config_file}: 'world' must be a mapping")
    if section.setdefault("type", world.value) != world.value:
        raise ConfigError(f"{config_file}: world.type is '{section['type']}' but the command asks for '{world.value}'")
    merged = cfgmod.merge(data, overrides)
    if world is WorldType.mesh and merged["world"].get("path") is None:
        raise ConfigError("--mesh is required for the mesh world (a PLY, OBJ or STL file; or world.path in --config)")
    return cfgmod.validate(merged, str(config_file or "command line"))


def overrides(seed=None, length=None, cycles=None, robots=None, mesh=None, lead_step=None) -> dict:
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


@app.command()
@errors
def simulate(
    world: WorldType = typer.Argument(..., help="lava-tube, hallway, sandpit or mesh."),
    out: Path = typer.Option(
        Path("recording.mcap"), "--out", "-o", help="Output .mcap file (or a folder for a rosbag2 directory)."
    ),
    seed: Optional[int] = SEED,
    config: Optional[Path] = CONFIG,
    length: Optional[float] = LENGTH,
    cycles: Optional[int] = typer.Option(None, "--cycles", help="Stop after this many platoon cycles."),
    robots: Optional[int] = typer.Option(None, "--robots", help="Robots in the platoon (default 2)."),
    lead_step: Optional[float] = typer.Option(None, "--lead-step", help="Lead step per cycle (m)."),
    mesh: Optional[Path] = MESH,
    compression: Optional[str] = typer.Option(
        None, "--compression", help="MCAP chunk compression: zstd (the default) or none."
    ),
    as_json: bool = JSON,
):
    """Simulate the platoon procedure in a world and record a ROS 2 bag (MCAP)."""
    from ..simulation.run import planned_cycles
    from ..simulation.run import simulate as run_simulation
    from ..simulation.worlds import build_world

    cfg = build_config(world, config, overrides(seed, length, cycles, robots, mesh, lead_step))
    with status(f"generating world '{cfg.world.type}'"):
        built = build_world(cfg.world, cfg.world_seed)
    total = planned_cycles(built, cfg)
    with PhaseBars() as bars:
        result = run_simulation(
            cfg,
            out,
            world=built,
            compression=compression,
            on_cycle=lambda c: bars("simulating lead 3D scans", c + 1, total),
        )
    data: dict[str, Any] = {
        "recording": str(result.path),
        "world": result.world.name,
        "world_path_m": result.world.length,
        "lead_scans": result.cycles,
        "messages": sum(result.messages.values()),
        "simulated_s": result.duration_s,
        "wall_s": result.wall_time_s,
        "bytes": _size(result.path),
        "panel_scans": len(result.platoon_log),
        "panel_scans_outside_limits": len(result.violations),
    }

    def table() -> None:
        t = Table(title=f"recording {result.path}", show_header=False)
        t.add_row("world", f"{data['world']} ({data['world_path_m']:.2f} m path)")
        t.add_row("lead 3D scans", str(data["lead_scans"]))
        t.add_row("messages", f"{data['messages']} ({data['bytes'] / 1e6:.1f} MB)")
        t.add_row("simulated time", f"{data['simulated_s']:.1f} s")
        t.add_row("wall time", f"{data['wall_s']:.1f} s")
        t.add_row("panel scans outside limits", f"{data['panel_scans_outside_limits']} of {data['panel_scans']}")
        stdout.print(t)

    emit(data, as_json, table)


def _size(path: Path) -> int:
    return path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


@world_app.command("export")
@errors
def world_export(
    world: WorldType = typer.Argument(...),
    out: Path = typer.Option(Path("world"), "--out", "-o", help="Output folder."),
    seed: Optional[int] = SEED,
    config: Optional[Path] = CONFIG,
    length: Optional[float] = LENGTH,
    mesh: Optional[Path] = MESH,
    as_json: bool = JSON,
):
    """Write a world's ground truth: mesh (PLY), centreline (CSV), world.json (length, spec)."""
    from ..simulation.worlds import build_world

    cfg = build_config(world, config, overrides(seed, length, mesh=mesh))
    with status("generating world"):
        w = build_world(cfg.world, cfg.world_seed)
    paths = w.export(out)
    data: dict[str, Any] = {
        "world": w.name,
        "centreline_m": w.length,
        "triangles": len(w.mesh.faces),
        "written": {kind: str(path) for kind, path in paths.items()},
    }

    def lines() -> None:
        stdout.print(f"{w.name}: centreline {w.length:.2f} m, {len(w.mesh.faces)} triangles", highlight=False)
        for kind, path in paths.items():
            stdout.print(f"  {kind}: {path}", highlight=False)

    emit(data, as_json, lines)


@app.command()
@errors
def calibrate(
    out: Path = typer.Option(
        Path("panel_error.yaml"), "--out", "-o", help="Mapping configuration to write (use with map --config)."
    ),
    config: Optional[Path] = typer.Option(
        None, "--config", "-c", help="Simulation profile (YAML) whose laser and panel to calibrate."
    ),
    placements: int = typer.Option(
        10, "--placements", min=1, help="Placements of the follower per grid position (49 positions)."
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the sand pit and the placements."),
    as_json: bool = JSON,
):
    """Calibrate the panel error model in the simulated sand pit (paper Sec. 4.2), for the graph."""
    from ..formats import atomic
    from ..simulation import calibration

    cfg = build_config(WorldType.sandpit, config, {})
    atomic.check_writable(out)
    total = len(calibration.SEPARATIONS) * len(calibration.BEARINGS) * placements
    done = [0]

    with PhaseBars() as bars:

        def placed() -> None:
            done[0] += 1
            bars("sand pit placements", done[0], total)

        rows = calibration.sand_pit_errors(cfg, placements, seed, progress=placed)
    model = calibration.fit_panel_error(rows)
    command = f"platoon-slam calibrate --placements {placements} --seed {seed}" + (
        f" --config {config}" if config else ""
    )
    calibration.write_model(out, model, f"`{command}`")
    regions = calibration.region_errors(rows)
    data = {"model": str(out), "regions": regions}

    def table() -> None:
        t = Table(title="panel measurement error in the sand pit", show_header=True)
        for col in ("region", "found", "position RMS", "heading RMS"):
            t.add_column(col)
        for label, region in (("< 2.5 m and < 30°", "near"), ("all", "all")):
            r = regions[region]
            t.add_row(label, f"{r['found']:.0%}", f"{r['position_rms_m']:.4f} m", f"{r['heading_rms_deg']:.2f}°")
        stdout.print(t)
        stdout.print(f"model written to {out} (platoon-slam map RECORDING --config {out})", highlight=False)

    emit(data, as_json, table)


@config_app.command("dump")
@errors
def config_dump(
    world: WorldType = typer.Option(WorldType.lava_tube, "--world", help="World section to show."),
    mapping: bool = typer.Option(False, "--mapping", help="The mapping configuration instead of the simulation's."),
    comments: bool = typer.Option(True, "--comments/--no-comments", help="Each key under its description and unit."),
):
    """Print the full default configuration as YAML (edit it and pass it with --config)."""
    from .. import config as cfgmod

    if mapping:
        typer.echo(cfgmod.dump(cfgmod.MappingConfig(), comments), nl=False)
        return
    data = {"world": {"type": world.value}}
    if world is WorldType.mesh:
        data["world"]["path"] = "my_cave.ply"
    typer.echo(cfgmod.dump(cfgmod.validate(data), comments), nl=False)


@config_app.command("schema")
@errors
def config_schema(
    mapping: bool = typer.Option(
        False, "--mapping", help="The mapping configuration's schema instead of the simulation's."
    ),
):
    """Print the configuration's JSON Schema (for editors that check YAML files as they are typed)."""
    import json

    from .. import config as cfgmod

    model = cfgmod.MappingConfig if mapping else cfgmod.SimulationConfig
    typer.echo(json.dumps(model.model_json_schema(), indent=2))
