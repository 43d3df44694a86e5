"""docs/benchmarks.md is generated from benchmarks/results/*.json (make bench-doc): the page in the
repository must be exactly what the results render to, small enough to read, and every result must
name the script that writes it."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture
def bench(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import render_doc
    import results

    return render_doc, results


def test_the_page_is_what_the_results_render_to(bench):
    render_doc, _ = bench
    assert render_doc.PAGE.read_text() == render_doc.render(), "docs/benchmarks.md is stale: run make bench-doc"


def test_the_page_is_under_25_kb_and_has_one_section_per_result(bench):
    render_doc, _ = bench
    page = render_doc.PAGE.read_text()
    assert len(page.encode()) < 25 * 1024
    names = sorted(p.stem for p in render_doc.RESULTS.glob("*.json"))
    assert len(re.findall(r"^## ", page, re.M)) == len(names)
    assert "session" not in page.lower()  # the page is the latest runs, not a diary


def test_every_result_names_its_script_and_provenance(bench):
    render_doc, _ = bench
    for path in render_doc.RESULTS.glob("*.json"):
        record = json.loads(path.read_text())
        script = shlex.split(record["command"])[1]
        assert (BENCHMARKS.parent / script).is_file(), f"{path.name}: {script} does not exist"
        assert re.fullmatch(r"[0-9a-f]{7,}(\+changes)?", record["commit"]), path.name
        assert re.match(r"\d{4}-\d\d-\d\d", record["date"]) and "cores" in record["machine"], path.name
        assert record["tables"] and all(len(r) == len(t["columns"]) for t in record["tables"] for r in t["rows"])


def test_results_save_json_that_renders_to_their_tables(bench, tmp_path, capsys):
    render_doc, results = bench
    run = results.Results("example", "An example", about="What it measures.")
    run.table(["graph", "seconds"], [["CSAIL", 0.04], ["manhattan", "0.39"]], title="Times")
    run.note("A note.")
    path = run.save(tmp_path)
    record = json.loads(path.read_text())
    assert record["tables"][0]["rows"] == [["CSAIL", "0.04"], ["manhattan", "0.39"]]
    assert record["commit"] and record["date"] and record["machine"]
    section = render_doc.section(record)
    assert capsys.readouterr().out == section  # what it prints is what the page will show
    assert "| graph | seconds |\n|---|---:|\n| CSAIL | 0.04 |\n| manhattan | 0.39 |\n" in section
    assert section.startswith("## An example\n") and "- A note.\n" in section
    with pytest.raises(ValueError, match="does not have 2 cells"):
        run.table(["graph", "seconds"], [["CSAIL"]])


def test_a_result_not_in_the_page_order_is_refused(bench, tmp_path):
    render_doc, results = bench
    run = results.Results("unlisted", "Unlisted", about="")
    run.table(["a"], [["1"]])
    run.save(tmp_path)
    with pytest.raises(SystemExit, match="unlisted not in render_doc.ORDER"):
        render_doc.render(tmp_path)
