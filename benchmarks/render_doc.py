"""docs/benchmarks.md from benchmarks/results/*.json: one section per benchmark, its latest run.

    python benchmarks/render_doc.py [--check]      (make bench-doc)

The page is generated: edit a benchmark's `about` text in its script, or re-run the benchmark.
Studies (benchmarks/results/studies/) are not on it: their findings are in docs/method.md.
`--check` exits 1 if the page differs from what the JSON renders to.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"
PAGE = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
ORDER = [  # the page's order: simulation, the methods, their speed and robustness, real data, tools
    "simulation",
    "compression",
    "methods",
    "long_runs",
    "platoons",
    "heading",
    "panel_error",
    "experiments",
    "speed",
    "soak",
    "online",
    "faults",
    "faults_others",
    "g2o",
    "carmen",
    "urg",
    "mrclam",
    "hannover",
    "viewer",
    "golden",
]
INTRO = """\
# Benchmarks

The latest run of every benchmark (`make bench-doc` renders `benchmarks/results/*.json`, which also hold the
per-seed data). Shared, noisy machines: compare figures within a table, not across sections.
"""
NUMBER = re.compile(r"^[*(]*[-−+~≈<>≤]?\s?[\d.,]+")


def section(record: dict[str, Any]) -> str:
    lines = [f"## {record['title']}", ""]
    took = f", {_duration(record['seconds'])}" if record.get("seconds") is not None else ""
    carried = " (not re-run)" if record.get("carried_over") else ""
    # the workers and the memory (24 GiB on every machine so far) do not change the figures
    command = re.sub(r" --workers \d+", "", record["command"])
    machine = re.sub(r", \d+ GiB$", "", record["machine"])
    lines += [f"`{command}` — commit {record['commit']}{carried}, {record['date']}, {machine}{took}.", ""]
    if record["about"]:
        lines += [record["about"], ""]
    for table in record["tables"]:
        lines += _table(table)
    lines += [f"- {note}" for note in record["notes"]]
    if record["notes"]:
        lines.append("")
    return "\n".join(lines) + "\n"


def _table(table: dict[str, Any]) -> list[str]:
    columns, rows = table["columns"], table["rows"]
    right = [
        all(NUMBER.match(row[i]) or row[i] in ("", "—", "-") for row in rows) and i > 0 for i in range(len(columns))
    ]
    lines = [f"{table['title']}:", ""] if table["title"] else []
    lines.append("| " + " | ".join(columns) + " |")
    lines.append("|" + "|".join("---:" if r else "---" for r in right) + "|")
    previous = None
    for row in rows:  # a first cell repeating the row above's is left blank (a table grouped by it)
        first = "" if row[0] == previous else row[0]
        lines.append("| " + " | ".join([first, *row[1:]]) + " |")
        previous = row[0]
    return lines + [""]


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def render(results: Path = RESULTS) -> str:
    records = {path.stem: json.loads(path.read_text()) for path in sorted(results.glob("*.json"))}
    unknown = sorted(set(records) - set(ORDER))
    if unknown:
        raise SystemExit(f"{results}: {', '.join(unknown)} not in render_doc.ORDER")
    return INTRO + "".join("\n" + section(records[name]) for name in ORDER if name in records)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 if the page is stale")
    args = parser.parse_args()
    page = render()
    if args.check:
        if PAGE.read_text() != page:
            sys.exit(f"{PAGE} is not what benchmarks/results/*.json render to: run make bench-doc")
        return
    PAGE.write_text(page)
    print(f"wrote {PAGE} ({len(page.encode()) / 1024:.1f} KB)", file=sys.stderr)


if __name__ == "__main__":
    main()
