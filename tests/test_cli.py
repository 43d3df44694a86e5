"""The command line: exit codes, one-line errors, config round trip, files written."""

import json

import yaml
from typer.testing import CliRunner

from platoon_slam import config as cfgmod
from platoon_slam.cli import app

runner = CliRunner()


def test_config_dump_round_trips(tmp_path):
    res = runner.invoke(app, ["config", "dump", "--world", "hallway"])
    assert res.exit_code == 0
    path = tmp_path / "c.yaml"
    path.write_text(res.stdout)
    loaded = cfgmod.load(path)
    assert loaded == cfgmod.validate({"world": {"type": "hallway"}})
    assert yaml.safe_load(res.stdout)["world"]["size_x"] == 21.96


def test_unknown_key_is_an_error_naming_it(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("platoon:\n  lead_stepp: 2\n")
    res = runner.invoke(app, ["simulate", "sandpit", "--config", str(path), "--out", str(tmp_path / "x.mcap")])
    assert res.exit_code == 2
    assert "unknown key 'platoon.lead_stepp'" in res.stderr and "bad.yaml" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "x.mcap").exists()


def test_bad_values_and_files_give_one_line_errors(tmp_path):
    res = runner.invoke(app, ["simulate", "lava-tube", "--length", "-3"])
    assert res.exit_code == 2 and "world.length" in res.stderr
    res = runner.invoke(app, ["simulate", "mesh", "--mesh", str(tmp_path / "nope.ply")])
    assert res.exit_code == 2 and "nope.ply" in res.stderr
    res = runner.invoke(app, ["info", str(tmp_path / "missing.mcap")])
    assert res.exit_code == 2 and "missing.mcap" in res.stderr
    blocked = tmp_path / "file"
    blocked.write_text("")
    res = runner.invoke(app, ["simulate", "sandpit", "--cycles", "1", "--out", str(blocked / "x.mcap")])
    assert res.exit_code == 2 and "x.mcap" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_world_type_conflict_is_reported(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("world:\n  type: hallway\n")
    res = runner.invoke(app, ["simulate", "lava-tube", "--config", str(path)])
    assert res.exit_code == 2 and "hallway" in res.stderr


def test_simulate_info_and_export(tmp_path):
    bag = tmp_path / "pit.mcap"
    res = runner.invoke(app, ["simulate", "sandpit", "--seed", "3", "--cycles", "2", "--out", str(bag)])
    assert res.exit_code == 0, res.output
    assert bag.is_file() and "lead 3D scans" in res.stdout
    res = runner.invoke(app, ["info", str(bag), "--json"])
    assert res.exit_code == 0
    summary = json.loads(res.stdout)
    assert summary["cycles"] == 3 and summary["ground_truth"]["world"]["name"] == "sandpit"
    res = runner.invoke(app, ["world", "export", "hallway", "--out", str(tmp_path / "hall")])
    assert res.exit_code == 0
    world = json.loads((tmp_path / "hall" / "world.json").read_text())
    assert abs(world["length_m"] - 79.64) < 0.05
    assert (tmp_path / "hall" / "world.ply").stat().st_size > 0


def test_map_and_evaluate_commands(tmp_path):
    bag = tmp_path / "tube.mcap"
    assert runner.invoke(app, ["simulate", "lava-tube", "--length", "8", "--out", str(bag)]).exit_code == 0
    out = tmp_path / "map"
    res = runner.invoke(app, ["map", str(bag), "--out", str(out), "--method", "platoon"])
    assert res.exit_code == 0, res.output
    for name in ("lead.tum", "follower.tum", "poses.mcap", "map.ply", "map.pcd", "map_top.png", "config.yaml", "summary.json"):
        assert (out / name).is_file(), name
    assert (out / "map_top.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cfgmod.validate_mapping(yaml.safe_load((out / "config.yaml").read_text())).method == "platoon"
    res = runner.invoke(app, ["evaluate", str(bag), str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "evaluation.json").read_text())
    assert report["lead"]["poses"] == json.loads((out / "summary.json").read_text())["cycles"]
    res = runner.invoke(app, ["evaluate", str(bag), str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "lead.tum" in res.stderr
    res = runner.invoke(app, ["view", str(out), "--points", "5000"])
    assert res.exit_code == 0, res.output
    html = (out / "view.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and '"total_points":%d' % report["map"]["points"] in html
    res = runner.invoke(app, ["view", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "no map.ply" in res.stderr


def test_mapping_config_dump_round_trips(tmp_path):
    res = runner.invoke(app, ["config", "dump", "--mapping"])
    assert res.exit_code == 0
    assert cfgmod.validate_mapping(yaml.safe_load(res.stdout)) == cfgmod.MappingConfig()
    bad = tmp_path / "m.yaml"
    bad.write_text("icp:\n  huber_: 1\n")
    res = runner.invoke(app, ["map", "x.mcap", "--config", str(bad)])
    assert res.exit_code == 2 and "unknown key 'icp.huber_'" in res.stderr
