"""The command line: exit codes, one-line errors, config round trip, files written."""

import json

import pytest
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
    for name in (
        "lead.tum",
        "follower.tum",
        "poses.mcap",
        "map.ply",
        "map.pcd",
        "map_top.png",
        "config.yaml",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    assert (out / "map_top.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cfgmod.validate_mapping(yaml.safe_load((out / "config.yaml").read_text())).method == "platoon"
    res = runner.invoke(app, ["evaluate", str(bag), str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "evaluation.json").read_text())
    assert report["lead"]["poses"] == json.loads((out / "summary.json").read_text())["cycles"]
    res = runner.invoke(app, ["evaluate", str(bag), str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "no such map folder" in res.stderr
    res = runner.invoke(app, ["view", str(out), "--points", "5000"])
    assert res.exit_code == 0, res.output
    html = (out / "view.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and '"total_points":%d' % report["map"]["points"] in html
    res = runner.invoke(app, ["view", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "no such map folder" in res.stderr


def test_mapping_config_dump_round_trips(tmp_path):
    res = runner.invoke(app, ["config", "dump", "--mapping"])
    assert res.exit_code == 0
    assert cfgmod.validate_mapping(yaml.safe_load(res.stdout)) == cfgmod.MappingConfig()
    bad = tmp_path / "m.yaml"
    bad.write_text("icp:\n  huber_: 1\n")
    res = runner.invoke(app, ["map", "x.mcap", "--config", str(bad)])
    assert res.exit_code == 2 and "unknown key 'icp.huber_'" in res.stderr


@pytest.mark.parametrize("mapping", [False, True])
def test_the_config_schema_accepts_what_the_configuration_accepts_and_refuses_what_it_refuses(mapping):
    """An editor checking a YAML file with the schema agrees with `--config`: the full default
    dump (every world type, for the simulation) is valid, an unknown key, a wrong type and a
    value out of its bounds are not."""
    import jsonschema

    res = runner.invoke(app, ["config", "schema", *(["--mapping"] if mapping else [])])
    assert res.exit_code == 0
    validator = jsonschema.Draft202012Validator(json.loads(res.stdout))
    if mapping:
        dumps = [runner.invoke(app, ["config", "dump", "--mapping"]).stdout]
        bad = [{"icp": {"huber_": 1}}, {"method": "magic"}, {"voxel": -0.1}]
    else:
        dumps = [
            runner.invoke(app, ["config", "dump", "--world", w]).stdout for w in ("lava-tube", "hallway", "sandpit")
        ]
        bad = [{"platoon": {"lead_stepp": 2}}, {"laser": {"beams": "many"}}, {"laser": {"range_max": -1.0}}]
    for text in dumps:
        validator.validate(yaml.safe_load(text))
    for data in bad:
        assert not validator.is_valid(data), data
        with pytest.raises(cfgmod.ConfigError):  # and the configuration refuses it too
            (cfgmod.validate_mapping if mapping else cfgmod.validate)(data)


def test_version_is_the_package_version_and_in_the_summary(tmp_path):
    from importlib.metadata import version

    import platoon_slam

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.strip() == f"platoon-slam {platoon_slam.__version__}"
    assert platoon_slam.__version__ == version("platoon-slam")  # one home: pyproject reads it from the package
    bag = tmp_path / "pit.mcap"
    assert runner.invoke(app, ["simulate", "sandpit", "--cycles", "2", "--out", str(bag)]).exit_code == 0
    assert runner.invoke(app, ["map", str(bag), "--out", str(tmp_path / "m"), "--method", "platoon"]).exit_code == 0
    assert json.loads((tmp_path / "m" / "summary.json").read_text())["version"] == platoon_slam.__version__


def _cli(*args, env=None, **kwargs):
    import os
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "platoon_slam.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        **kwargs,
    )


def test_results_go_to_stdout_progress_and_logs_to_stderr(tmp_path):
    bag = tmp_path / "tube.mcap"
    res = _cli("simulate", "lava-tube", "--length", "8", "--out", bag)
    assert (
        res.returncode == 0 and "simulating" in res.stderr and "━" not in res.stdout and "lead 3D scans" in res.stdout
    )
    res = _cli("map", bag, "--out", tmp_path / "m")
    assert res.returncode == 0, res.stderr
    assert "map of" in res.stdout and "━" not in res.stdout and "mapping" not in res.stdout.split("map of")[0]
    for phase in ("mapping (seconds of the recording)", "optimising the graph", "closing loops", "building the map"):
        assert phase in res.stderr
    res = _cli("--quiet", "map", bag, "--out", tmp_path / "m2", "--json")
    assert res.returncode == 0 and res.stderr == ""  # --quiet: no bars, no logs
    data = json.loads(res.stdout)  # --json: the result alone, machine-readable
    assert data["summary"]["cycles"] == json.loads((tmp_path / "m2" / "summary.json").read_text())["cycles"]
    assert set(data["written"]) >= {"lead_tum", "map_ply", "summary", "manifest"}
    res = _cli("--log-level", "info", "map", bag, "--out", tmp_path / "m3", "--method", "platoon", "--json")
    assert json.loads(res.stdout)["summary"]["cycles"] > 0 and "INFO" in res.stderr and "mapped in" in res.stderr


def test_view_open_without_a_browser_says_so(tmp_path):
    bag = tmp_path / "pit.mcap"
    assert runner.invoke(app, ["simulate", "sandpit", "--cycles", "2", "--out", str(bag)]).exit_code == 0
    assert runner.invoke(app, ["map", str(bag), "--out", str(tmp_path / "m"), "--method", "platoon"]).exit_code == 0
    res = _cli(
        "view",
        tmp_path / "m",
        "--open",
        "--points",
        "2000",
        env={"BROWSER": str(tmp_path / "no-such-browser"), "DISPLAY": "", "WAYLAND_DISPLAY": ""},
    )
    assert res.returncode == 0 and (tmp_path / "m" / "view.html").is_file()
    assert "warning: no browser was found" in res.stderr and str(tmp_path / "m" / "view.html") in res.stderr


def test_ctrl_c_says_the_run_can_be_resumed_and_how(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate

    recording = tmp_path / "tube.mcap"
    simulate(validate({"seed": 3, "world": {"type": "lava-tube", "length": 60.0}}), recording)
    (tmp_path / "cfg.yaml").write_text("checkpoint_every: 3\n")
    out = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "platoon_slam.cli",
        "map",
        str(recording),
        "--out",
        str(out),
        "--config",
        str(tmp_path / "cfg.yaml"),
    ]

    def as_in_a_terminal():  # Ctrl-C neither ignored nor blocked, whatever the test runner left
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    run = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=as_in_a_terminal,
    )
    deadline = time.time() + 300
    while not (out / "checkpoint" / "state.npz").exists() and run.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    if run.poll() is not None:  # a Ctrl-C now would come after the end: say what the run did
        pytest.fail(
            f"the run ended (exit {run.returncode}) before a checkpoint was seen: {run.communicate()[1][-3000:]}"
        )
    os.killpg(run.pid, signal.SIGINT)  # Ctrl-C reaches the terminal's whole process group
    stdout, stderr = run.communicate(timeout=120)
    assert run.returncode == 130 and "Traceback" not in stderr, stderr
    message = stderr.strip().splitlines()[-1]
    assert message.startswith("error: interrupted; no outputs were written") and str(out / "checkpoint") in message
    again = message.split("carry on with `")[1].rstrip("`")
    assert again.startswith("platoon-slam map") and again.endswith("--resume") and "--config" in again
    res = subprocess.run([sys.executable, "-m", "platoon_slam.cli", *again.split()[1:]], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr  # the command it gives carries the run on to its end
    assert (out / "lead.tum").is_file() and not (out / "checkpoint").exists()


def test_a_folder_never_mixes_two_runs(tmp_path):
    bag = tmp_path / "pit.mcap"
    assert runner.invoke(app, ["simulate", "sandpit", "--cycles", "3", "--out", str(bag)]).exit_code == 0
    out = tmp_path / "m"
    assert runner.invoke(app, ["map", str(bag), "--out", str(out)]).exit_code == 0
    for command in (["mesh", str(out)], ["view", str(out), "--points", "2000"], ["evaluate", str(bag), str(out)]):
        assert runner.invoke(app, command).exit_code == 0
    (out / "my notes.txt").write_text("the user's own file")
    listed = json.loads((out / "manifest.json").read_text())["files"]
    assert {"graph.g2o", "mesh.ply", "cross_sections.svg", "view.html", "evaluation.json"} <= set(listed)
    assert listed["mesh.ply"]["by"] == "mesh" and listed["graph.g2o"]["by"] == "map"
    assert set(listed) == {p.name for p in out.iterdir()} - {"my notes.txt", "manifest.json"}
    res = runner.invoke(app, ["map", str(bag), "--out", str(out), "--method", "platoon"])
    assert res.exit_code == 2 and "--overwrite" in res.stderr and (out / "graph.g2o").is_file()  # refused, nothing lost
    res = runner.invoke(app, ["map", str(bag), "--out", str(out), "--method", "platoon", "--overwrite"])
    assert res.exit_code == 0
    left = {p.name for p in out.iterdir()}
    assert not left & {"graph.g2o", "mesh.ply", "mesh.obj", "cross_sections.svg", "view.html", "evaluation.json"}
    assert "my notes.txt" in left  # not ours: left alone
    assert set(json.loads((out / "manifest.json").read_text())["files"]) == left - {"my notes.txt", "manifest.json"}


def test_unknown_keys_get_the_nearest_known_key_at_their_place():
    import pytest

    from platoon_slam.errors import ConfigError

    for data, where, suggestion in [
        ({"platoon": {"lead_stepp": 1}}, "platoon.lead_stepp", "lead_step"),
        ({"world": {"type": "mesh", "path": "a.ply", "strat": [0, 0, 0]}}, "world.strat", "start"),
        ({"slip": {"sand": {"slip_meen": 0.2}}}, "slip.sand.slip_meen", "slip_mean"),
    ]:
        with pytest.raises(ConfigError, match=f"unknown key '{where}' \\(did you mean '{suggestion}'\\?\\)"):
            cfgmod.validate(data)
    with pytest.raises(
        ConfigError, match=r"unknown key 'single_robot.graph.loop.radiuss' \(did you mean 'radius_m'\?\)"
    ):
        cfgmod.validate_mapping({"single_robot": {"graph": {"loop": {"radiuss": 3}}}})
    with pytest.raises(ConfigError) as err:
        cfgmod.validate({"zzz": 1})
    assert "did you mean" not in str(err.value)  # nothing near: no guess
    # A material's slip entry holds only what it changes; the rest keeps its defaults.
    assert cfgmod.validate({"slip": {"sand": {"slip_mean": 0.4}}}).slip["sand"].slip_sigma == 0.10
