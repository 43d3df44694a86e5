"""`platoon-slam experiment`: seeds in parallel with per-seed results that do not depend on
the worker count, kept recordings reused, reports (Markdown and self-contained HTML) that
rebuild from the saved results."""

import json
import re

import pytest
from typer.testing import CliRunner

from platoon_slam import experiments
from platoon_slam.cli import app
from platoon_slam.errors import ConfigError, PlatoonSlamError

SHORT = {"world": {"length": 10.0}}  # a short tube keeps the test quick; the default is 32 m
runner = CliRunner()


def _numbers(folder):
    saved = json.loads((folder / "results.json").read_text())
    return [{k: v for k, v in r["methods"].items()} for r in saved["results"]], saved


@pytest.mark.slow
def test_lava_tube_experiment_parallel_equals_serial_and_reuses_recordings(tmp_path):
    parallel, serial = tmp_path / "parallel", tmp_path / "serial"
    md, page = experiments.run("lava-tube", parallel, [0, 1], workers=2, overrides=SHORT)
    stages = []  # seed 1 alone, in this process: its steps reach the caller
    experiments.run("lava-tube", serial, [1], workers=1, overrides=SHORT, on_stage=stages.append)
    assert stages[0] == "seed_1: simulating" and stages[-1] == "writing the report"
    assert {"seed_1: mapping with graph", "seed_1: meshing the graph map", "seed_1: writing the viewer page"} <= set(
        stages
    )
    a, saved = _numbers(parallel)
    b, _ = _numbers(serial)
    for x, y in zip(a[1:], b):  # seed 1: every figure but the timings
        for method in x:
            assert {k: v for k, v in x[method].items() if k != "map_seconds"} == {
                k: v for k, v in y[method].items() if k != "map_seconds"
            }
    assert saved["seeds"] == [0, 1] and saved["configuration"]["simulation"]["world"]["length"] == 10.0
    graph = a[0]["graph"]
    assert abs(graph["tube_length"]["error_vs_reference_m"]) < 0.15 and graph["mesh"]["watertight"]
    assert (
        graph["lead"]["end_error_m"] < a[0]["platoon-icp"]["lead"]["end_error_m"]
    )  # the graph beats the paper's method
    # The report: the paper's figure beside ours, figures as PNG and SVG, HTML self-contained.
    text = md.read_text()
    assert "30.97" in text and "| graph |" in text
    for figure in ("tube_isometric", "tube_top", "tube_sections"):
        assert (parallel / "figures" / f"{figure}.png").is_file() and (parallel / "figures" / f"{figure}.svg").is_file()
    html = page.read_text()
    assert html.count("data:image/png;base64,") == 3
    assert not re.search(r'(src|href)="(?!data:)', html)  # nothing to fetch
    # A rerun keeps the recordings (same settings); `report` rebuilds the same text.
    recording = experiments.recording_path(parallel, 0)
    stamp = recording.stat().st_mtime_ns
    stages = []
    experiments.run("lava-tube", parallel, [0], workers=1, overrides=SHORT, on_stage=stages.append)
    assert recording.stat().st_mtime_ns == stamp and not any("simulating" in text for text in stages)
    before = md.read_text()
    md.unlink()
    result = runner.invoke(app, ["report", str(parallel)])
    assert result.exit_code == 0, result.output
    assert md.read_text().split("\n", 3)[3] == before.split("\n", 3)[3]  # all but the run's time line


def test_experiment_errors_name_what_is_wrong(tmp_path):
    with pytest.raises(PlatoonSlamError, match="no experiment 'nope'"):
        experiments.run("nope", tmp_path)
    with pytest.raises(ConfigError, match="world.lenght"):
        experiments.run("lava-tube", tmp_path, [0], overrides={"world": {"lenght": 3}})
    result = runner.invoke(app, ["report", str(tmp_path / "empty")])
    assert result.exit_code == 2 and "no results.json" in result.stderr


@pytest.mark.slow
def test_hallway_experiment_reports_every_method_beside_the_paper(tmp_path):
    small = {"world": {"size_x": 8.0, "size_y": 6.0}, "platoon": {"lead_step": 0.9}}  # a 24 m loop, not 80 m
    md, _ = experiments.run("hallway", tmp_path, [0], workers=1, overrides=small)
    methods = json.loads((tmp_path / "results.json").read_text())["results"][0]["methods"]
    assert list(methods) == ["odometry", "platoon", "platoon-icp", "graph"]
    graph = methods["graph"]
    assert graph["rectangle"]["true_m"] == [8.0, 6.0]
    assert graph["lead"]["end_error_m"] < 0.10 and max(map(abs, graph["rectangle"]["error_m"])) < 0.10
    assert methods["odometry"]["lead"]["end_error_m"] > graph["lead"]["end_error_m"]
    text = md.read_text()
    assert "0.63" in text and "22.59" in text and "| graph | " in text
    assert (tmp_path / "figures" / "hallway_maps.png").is_file() and (
        tmp_path / "seed_0" / "graph" / "view.html"
    ).is_file()


def test_sandpit_experiment_fits_the_model_the_graph_can_use(tmp_path):
    from platoon_slam.config import read_yaml, validate_mapping
    from platoon_slam.simulation.calibration import BEARINGS, SEPARATIONS

    md, _ = experiments.run("sandpit", tmp_path, [0, 1], workers=2)
    saved = json.loads((tmp_path / "results.json").read_text())
    for r in saved["results"]:
        assert len(r["rows"]) == len(SEPARATIONS) * len(BEARINGS) * 5 and r["near"]["found"] > 0.95
        assert r["near"]["position_rms_m"] < 0.02  # the paper's figure, for a rigid panel
    model = validate_mapping(read_yaml(tmp_path / "panel_error.yaml")).graph.panel.error_model
    assert model.order == 4 and len(model.position) == 15
    text = md.read_text()
    assert "≈ 0.02" in text and (tmp_path / "figures" / "sandpit_error.svg").is_file()


def test_error_growth_experiment_predicts_and_fits_the_growth(tmp_path):
    md, _ = experiments.run("error-growth", tmp_path, [0, 1], workers=2)
    for r in json.loads((tmp_path / "results.json").read_text())["results"]:
        assert r["path_m"] > 20 and len(r["error_m"]) == len(r["travelled_m"])
        assert r["predicted_m"][0] == 0.0 and r["cycles_predicted"] >= 0.8 * (len(r["error_m"]) - 1)
        assert 0 < r["slope_mm_per_m"] < 30  # grows, and under the paper's 20 mm/m give or take
        # The model's prediction is of the same order as what happens (both are RMS-like).
        assert 0.2 < max(r["predicted_m"]) / max(r["error_m"]) < 5
    assert "≈ 20" in md.read_text() and (tmp_path / "figures" / "error_growth.png").is_file()


def test_index_of_all_experiments_puts_headlines_beside_the_paper(tmp_path):
    experiments.run("sandpit", tmp_path / "sandpit", [0], workers=1)
    experiments.run("error-growth", tmp_path / "error-growth", [0], workers=1)
    md, page = experiments.write_index(tmp_path, ["sandpit", "error-growth"])
    text = md.read_text()
    assert "≈ 0.02" in text and "≈ 20" in text and "`sandpit/report.html`" in text and page.is_file()


def test_a_failing_seed_keeps_the_others_and_is_reported(tmp_path, monkeypatch):
    from platoon_slam.experiments import sandpit

    real = sandpit.run_seed

    def flaky(seed, *args):
        if seed == 1:
            raise RuntimeError("disk full")
        return real(seed, *args)

    monkeypatch.setattr(sandpit, "run_seed", flaky)
    with pytest.raises(PlatoonSlamError, match=r"seeds \[1\] failed .*disk full"):
        experiments.run("sandpit", tmp_path, [0, 1], workers=1)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["seeds"] == [0] and "disk full" in saved["failed"]["1"]
    assert "Failed seeds" in (tmp_path / "report.md").read_text()


def test_overrides_reach_the_sand_pit_which_simulates_on_its_own(tmp_path):
    # The paper's swaying panel (configs/paper.yaml) must show as the paper's ~2 cm error.
    swaying = {"panel": {"sway_m": 0.015, "sway_deg": 1.0}}
    experiments.run("sandpit", tmp_path, [0], workers=1, overrides=swaying)
    near = json.loads((tmp_path / "results.json").read_text())["results"][0]["near"]["position_rms_m"]
    assert 0.012 < near < 0.04


def test_a_one_seed_report_says_what_it_is(tmp_path):
    # `experiment sandpit --seeds 1` once said "1 seeds ... on 2 worker processes", gave "± 0.0000"
    # and pointed to a recordings/ folder the sand pit never writes.
    md, _ = experiments.run("sandpit", tmp_path, [0], workers=2)
    text = md.read_text()
    first = text.splitlines()[2]
    assert first.startswith("1 seed (0), ") and "in one process" in first and "no spread" in first
    assert "recordings/" not in text and not (tmp_path / "recordings").exists()
    assert "± 0.0" not in text and "1 seeds" not in text
    md, _ = experiments.run("sandpit", tmp_path / "two", [0, 1], workers=2)
    first = md.read_text().splitlines()[2]
    assert first.startswith("2 seeds (0, 1), ") and "on 2 worker processes" in first and "Mean ± standard" in first
