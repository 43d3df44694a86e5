"""A benchmark's results: tables and notes, saved as JSON in benchmarks/results/NAME.json with the
commit, machine and date they were measured at; `render_doc.py` turns them into docs/benchmarks.md.

    results = Results("g2o", "Pose-graph back-end on the g2o benchmarks", about=__doc__)
    results.table(["graph", "seconds"], [["CSAIL", "0.04"]])
    results.save()  # writes the JSON and prints the section's Markdown to stdout

Cells are text, formatted by the benchmark (it knows each figure's precision); `data` keeps the
raw figures (per seed, per run) for anyone who wants to compute more from them.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"
STARTED = time.perf_counter()  # a benchmark imports this module first thing: its run's start
REPO = Path(__file__).resolve().parents[1]


class Results:
    def __init__(self, name: str, title: str, about: str):
        self.name, self.title, self.about = name, title, about.strip()
        self.tables: list[dict[str, Any]] = []
        self.notes: list[str] = []
        self.data: Any = None
        self.seconds: float | None = None  # the run's length, where the script measures it itself

    def table(self, columns: list[str], rows: list[list[Any]], title: str = "") -> None:
        if any(len(row) != len(columns) for row in rows):
            raise ValueError(
                f"{self.name}: a row of table {title or len(self.tables)} does not have {len(columns)} cells"
            )
        self.tables.append({"title": title, "columns": columns, "rows": [[str(c) for c in row] for row in rows]})

    def note(self, text: str) -> None:
        self.notes.append(text)

    def record(self) -> dict[str, Any]:
        return {
            "benchmark": self.name,
            "title": self.title,
            "about": self.about,
            "command": command_line(),
            "commit": commit(),
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": machine(),
            "seconds": round(time.perf_counter() - STARTED if self.seconds is None else self.seconds, 1),
            "tables": self.tables,
            "notes": self.notes,
            "data": self.data,
        }

    def save(self, directory: Path = RESULTS) -> Path:
        from render_doc import section

        record = self.record()
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"{self.name}.json"
        path.write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n")
        print(section(record), end="")
        print(f"wrote {path}", file=sys.stderr)
        return path


def command_line() -> str:
    script = Path(sys.argv[0])
    shown = f"benchmarks/{script.name}" if script.parent.resolve() == RESULTS.parent else str(script)
    return " ".join(["python", shown, *sys.argv[1:]])


def commit() -> str:
    """The short commit of the code measured, with '+changes' if src/ or benchmarks/ differ from it."""

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True).stdout.strip()

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    changed = git("status", "--porcelain", "--", "src", "benchmarks/*.py")
    return head + ("+changes" if changed else "")


def cpu_model() -> str | None:
    """The processor's model name, as /proc/cpuinfo gives it (None where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def machine() -> str:
    """Cores, CPU model and memory: what decides the timings."""
    model = cpu_model() or platform.processor() or platform.machine()
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (OSError, ValueError):
        memory = float("nan")
    return f"{os.cpu_count()} cores ({model}), {memory:.0f} GiB"
