"""Every command given bad input answers with one `error:` line naming what is wrong, exit code
2 and no traceback; the sweep must cover every command the CLI has."""

import gzip

import pytest
import trimesh
import typer
from typer.testing import CliRunner

from platoon_slam.cli import app
from platoon_slam.config import MappingConfig, SimulationConfig, dump

runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Inputs a user may give by mistake, and one real recording and map folder."""
    d = tmp_path_factory.mktemp("bad")
    (d / "empty_dir").mkdir()
    (d / "empty.txt").write_text("")
    (d / "notes.txt").write_text("measurements of the tube\n12 m to the skylight\n")
    (d / "blocked").write_text("a file where a folder is expected")
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.export(d / "tube.ply", encoding="ascii")
    text = (d / "tube.ply").read_bytes()
    (d / "cut.ply").write_bytes(text[: int(len(text) * 0.8)])
    (d / "simulation.yaml").write_text(dump(SimulationConfig()))
    (d / "mapping.yaml").write_text(dump(MappingConfig()))
    (d / "typo.yaml").write_text("graph:\n  loop:\n    enabld: false\n")
    with gzip.open(d / "room.log.gz", "wt") as f:
        f.write("ODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    (d / "garbage.g2o").write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 x\n")
    (d / "graph.g2o").write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n")
    bag = d / "pit.mcap"
    assert runner.invoke(app, ["simulate", "sandpit", "--cycles", "2", "--out", str(bag)]).exit_code == 0
    assert runner.invoke(app, ["map", str(bag), "--out", str(d / "run"), "--method", "platoon"]).exit_code == 0
    return d


# (arguments, with {d} the folder above; a text the error must hold)
CASES = [
    (["simulate", "lava-tube", "--seed", "-1"], "--seed"),
    (["simulate", "lava-tube", "--length", "2", "--out", "{d}/x.mcap"], "lower floor_elevation_change"),
    (["simulate", "lava-tube", "--length", "-3"], "world.length"),
    (["simulate", "mesh"], "--mesh is required"),
    (["simulate", "mesh", "--mesh", "{d}/nope.ply"], "nope.ply: mesh file not found"),
    (["simulate", "mesh", "--mesh", "{d}/cut.ply"], "cut.ply: the PLY header declares"),
    (["simulate", "sandpit", "--config", "{d}/mapping.yaml"], "this looks like a mapping configuration"),
    (["simulate", "sandpit", "--robots", "9"], "platoon.robots"),
    (["simulate", "sandpit", "--compression", "lz5", "--out", "{d}/x.mcap"], "unknown compression 'lz5'"),
    (["simulate", "sandpit", "--cycles", "1", "--out", "{d}/blocked/x.mcap"], "x.mcap"),
    (["map"], "Missing argument"),
    (["map", "{d}/missing.mcap"], "missing.mcap: no such file"),
    (["map", "{d}/empty_dir"], "no metadata.yaml (a rosbag2 folder)"),
    (["map", "{d}/empty.txt"], "empty.txt: the file is empty"),
    (["map", "{d}/notes.txt"], "not a CARMEN log"),
    (["map", "{d}/pit.mcap", "--config", "{d}/simulation.yaml"], "this looks like a simulation configuration"),
    (["map", "{d}/pit.mcap", "--config", "{d}/typo.yaml"], "did you mean 'enabled'?"),
    (["map", "{d}/pit.mcap", "--out", "{d}/run"], "--overwrite"),
    (["map", "{d}/pit.mcap", "--method", "magic"], "--method"),
    (["info", "{d}/empty_dir"], "no metadata.yaml"),
    (["info", "{d}/room.log.gz"], "a CARMEN log, not a ROS bag"),
    (["evaluate", "{d}/missing.mcap", "{d}/run"], "missing.mcap"),
    (["evaluate", "{d}/pit.mcap", "{d}/empty_dir"], "empty_dir"),
    (["view", "{d}/empty_dir"], "empty_dir"),
    (["view", "{d}/run", "--points", "10"], "--points"),
    (["view", "{d}/run", "--out", "{d}/no/such/page.html"], "does not exist"),
    (["mesh", "{d}/empty_dir"], "empty_dir"),
    (["export", "{d}/empty_dir"], "empty_dir"),
    (["export", "{d}/run", "--voxel", "0"], "--voxel"),
    (["optimize", "{d}/missing.g2o", "--out", "{d}/x.g2o"], "missing.g2o"),
    (["optimize", "{d}/garbage.g2o", "--out", "{d}/x.g2o"], "garbage.g2o:2"),
    # The output is checked before anything is read or solved: the missing graph is not reached.
    (["optimize", "{d}/missing.g2o", "--out", "{d}/no/such/dir/x.g2o"], "the folder {d}/no/such/dir does not exist"),
    (["experiment", "bogus", "--out", "{d}/exp"], "no experiment 'bogus'"),
    (["experiment", "hallway", "--out", "{d}/exp", "--seeds", "0"], "--seeds"),
    (["report", "{d}/empty_dir"], "empty_dir"),
    (["calibrate", "--placements", "0"], "--placements"),
    (["calibrate", "--out", "{d}/no/such/dir/pm.yaml"], "does not exist"),
    (["world", "export", "lava-tube", "--seed", "-1"], "--seed"),
    (["world", "export", "hallway", "--out", "{d}/blocked"], "blocked"),
    (["config", "dump", "--world", "moon"], "--world"),
    (["config", "schema", "--world", "moon"], "--world"),
    (["demo", "--out", "{d}/blocked/demo"], "blocked"),
    (["--log-level", "loud", "info", "x"], "--log-level"),
    (["bogus"], "No such command 'bogus'"),
]


@pytest.mark.parametrize("args, expected", CASES, ids=[" ".join(a)[:60] for a, _ in CASES])
def test_bad_input_is_one_error_line_with_exit_code_2(files, args, expected):
    args = [a.format(d=files) for a in args]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, (res.exit_code, res.output)
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert expected.format(d=files) in lines[0], lines[0]
    assert res.stdout == ""


def test_the_sweep_covers_every_command():
    root = typer.main.get_command(app)

    def names(group, prefix=()):
        for name, command in group.commands.items():
            if hasattr(command, "commands"):
                yield from names(command, prefix + (name,))
            else:
                yield prefix + (name,)

    swept = {tuple(args[:3]) for args, _ in CASES}
    missing = [" ".join(c) for c in names(root) if not any(s[: len(c)] == c for s in swept)]
    assert not missing, f"commands without a bad-input case: {missing}"


def test_an_unexpected_failure_is_one_line_and_exit_code_1(monkeypatch, tmp_path):
    from platoon_slam.datasets import rosbag

    def broken(path):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(rosbag, "summarize", broken)
    res = runner.invoke(app, ["info", str(tmp_path / "x.mcap")])
    assert res.exit_code == 1
    assert (
        res.stderr.startswith("error: unexpected failure (ZeroDivisionError: a bug)") and "Traceback" not in res.output
    )
    res = runner.invoke(app, ["--log-level", "debug", "info", str(tmp_path / "x.mcap")])
    assert res.exit_code == 1 and "Traceback" in res.stderr  # asked for: the traceback, for a bug report
