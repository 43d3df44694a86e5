"""The paper's experiments (Sec. 4), one command each: `platoon-slam experiment NAME --out DIR`.

Each experiment simulates one recording per seed (kept in DIR/recordings and reused on a
rerun unless asked to simulate afresh), runs its analysis on every seed in parallel worker
processes (each seed's result depends on the seed alone, not on the worker count), saves
every number in DIR/results.json and writes DIR/report.md and DIR/report.html beside the
paper's figures. `platoon-slam report DIR` rebuilds the report from the saved results.
"""

from __future__ import annotations

import functools
import importlib
import json
import logging
import platform
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib import metadata
from pathlib import Path
from typing import Callable, Optional

from ..errors import PlatoonSlamError
from ..formats import atomic

log = logging.getLogger(__name__)
# Experiment name -> module in this package, in the paper's order.
MODULES = {"hallway": "hallway", "sandpit": "sandpit", "error-growth": "error_growth", "lava-tube": "lava_tube"}
RESULTS = "results.json"


_on_stage: Optional[Callable[[str], None]] = None  # the caller's listener while seeds run in this process


def stage(text: str) -> None:
    """What the running seed does now: logged, and passed to ``run``'s ``on_stage`` when the
    seeds run in the caller's process (worker processes only log it)."""
    log.info(text)
    if _on_stage is not None:
        _on_stage(text)


def names() -> list[str]:
    return list(MODULES)


def get(name: str):
    """The experiment's module (SEEDS, simulation, run_seed, report, headline)."""
    if name not in MODULES:
        raise PlatoonSlamError(f"no experiment '{name}'; the experiments are: {', '.join(MODULES)} (or all)")
    return importlib.import_module(f"{__name__}.{MODULES[name]}")


def recording_path(folder: Path, seed: int) -> Path:
    return Path(folder) / "recordings" / f"seed_{seed}.mcap"


def simulation(module, seed: int, overrides: dict) -> dict:
    """The experiment's simulation of ``seed`` with the user's ``overrides`` merged in."""
    from ..config import merge

    return merge(module.simulation(seed), overrides)


def _run_seed(name: str, seed: int, folder: str, fresh: bool, overrides: dict, mapping: dict) -> dict:
    """One seed, in a worker process: its recording (simulated unless kept), its analysis."""
    from ..config import validate
    from ..simulation.run import simulate

    module = get(name)
    sim = simulation(module, seed, overrides)
    recording = recording_path(Path(folder), seed) if getattr(module, "NEEDS_RECORDING", True) else None
    if recording is not None and (fresh or not recording.exists()):
        recording.parent.mkdir(parents=True, exist_ok=True)
        stage(f"seed_{seed}: simulating")
        simulate(validate(sim, f"experiment {name}"), recording)
    started = time.perf_counter()
    # sim: for the experiments that simulate in their own way (the sand pit places the robots).
    result = module.run_seed(seed, recording, Path(folder) / f"seed_{seed}", mapping, sim)
    return {"seed": seed, "seconds": time.perf_counter() - started, **result}


def run(
    name: str,
    folder: Path | str,
    seeds: Optional[list[int]] = None,
    workers: int = 2,
    fresh: bool = False,
    overrides: Optional[dict] = None,
    on_seed: Callable[[int], None] = lambda seed: None,
    mapping: Optional[dict] = None,
    on_stage: Optional[Callable[[str], None]] = None,
) -> tuple[Path, Path]:
    """Run experiment ``name`` into ``folder``, with ``overrides`` merged into every seed's
    simulation and ``mapping`` into every method's mapping configuration (a panel error model
    calibrated for the simulated noise, say); returns (report.md, report.html). A kept recording is reused only if it
    was simulated with the same settings (else it is simulated again). ``on_seed`` hears of
    each finished seed; ``on_stage`` of each step (see ``stage``) where the seeds run in this
    process (one worker or one seed)."""
    from ..config import validate, validate_mapping

    module = get(name)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    seeds = list(range(module.SEEDS)) if seeds is None else list(seeds)
    overrides = overrides or {}
    mapping = mapping or {}
    validate(simulation(module, seeds[0], overrides), f"experiment {name}")  # a bad key fails here, before any work
    validate_mapping(mapping, f"experiment {name} mapping")
    fresh = fresh or _settings_changed(folder, overrides)
    started = time.perf_counter()
    results, failed = _run_seeds(name, seeds, folder, fresh, overrides, mapping, workers, on_seed, on_stage)
    if not results:
        raise PlatoonSlamError(
            f"experiment {name}: every seed failed; " + "; ".join(f"seed {s}: {e}" for s, e in failed.items())
        )
    saved = _saved(name, module, seeds, results, failed, workers, started, overrides, mapping)
    atomic.write_text(folder / RESULTS, json.dumps(saved, indent=2) + "\n")
    if on_stage is not None:
        on_stage("writing the report")
    report = write_report(folder)
    if failed:
        raise PlatoonSlamError(
            f"experiment {name}: seeds {sorted(failed)} failed (the report has the other seeds, "
            f"{report[0]}): " + "; ".join(f"seed {s}: {e}" for s, e in failed.items())
        )
    return report


def _saved(
    name: str,
    module,
    seeds: list[int],
    results: dict,
    failed: dict,
    workers: int,
    started: float,
    overrides: dict,
    mapping: dict,
) -> dict:
    """What results.json keeps: the seeds done and failed, how they ran, the configuration, the results."""
    done = [s for s in seeds if s in results]
    used = 1 if workers <= 1 or len(seeds) == 1 else min(workers, len(seeds))  # processes the seeds ran in
    saved = {
        "experiment": name,
        "seeds": done,
        "failed": failed,
        "workers": used,
        "seconds": time.perf_counter() - started,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "versions": versions(),
        "configuration": {
            "simulation": simulation(module, done[0], overrides),
            "overrides": overrides,
            "mapping": mapping,
            "methods": getattr(module, "METHODS", {}),
        },
        "results": [results[s] for s in done],
    }
    return saved


def _run_seeds(
    name: str,
    seeds: list[int],
    folder: Path,
    fresh: bool,
    overrides: dict,
    mapping: dict,
    workers: int,
    on_seed: Callable[[int], None],
    on_stage: Optional[Callable[[str], None]],
) -> tuple[dict, dict]:
    """Each seed's results, in this process (one worker or one seed) or a pool of them; and
    the error of each seed that failed (one bad seed must not lose the others)."""
    global _on_stage
    results, failed = {}, {}

    def finished(seed: int, outcome: Callable[[], dict]) -> None:
        try:
            results[seed] = outcome()
        except Exception as err:  # kept, reported, raised by the caller
            failed[seed] = f"{type(err).__name__}: {err}"
            log.error("experiment %s, seed %d failed: %s", name, seed, failed[seed])
        on_seed(seed)

    if workers <= 1 or len(seeds) == 1:
        _on_stage = on_stage
        try:
            for seed in seeds:
                finished(seed, functools.partial(_run_seed, name, seed, str(folder), fresh, overrides, mapping))
        finally:
            _on_stage = None
    else:
        with ProcessPoolExecutor(min(workers, len(seeds))) as pool:
            jobs = {pool.submit(_run_seed, name, seed, str(folder), fresh, overrides, mapping): seed for seed in seeds}
            for job in as_completed(jobs):
                finished(jobs[job], job.result)
    return results, failed


def _settings_changed(folder: Path, overrides: dict) -> bool:
    """Whether the kept recordings were simulated with other overrides than these."""
    try:
        return json.loads((folder / RESULTS).read_text())["configuration"].get("overrides", {}) != overrides
    except (OSError, ValueError, KeyError):
        return False  # no earlier run on record: recordings there are taken as they are


def write_report(folder: Path | str) -> tuple[Path, Path]:
    """report.md and report.html from the saved results (and the seeds' saved outputs)."""
    from ..outputs import figures
    from .document import Code, Document, Heading, Paragraph

    folder = Path(folder)
    try:
        saved = json.loads((folder / RESULTS).read_text())
    except FileNotFoundError:
        raise PlatoonSlamError(
            f"{folder}: no {RESULTS} here (run `platoon-slam experiment NAME --out {folder}` first)"
        ) from None
    except json.JSONDecodeError as err:
        raise PlatoonSlamError(f"{folder / RESULTS}: not valid JSON ({err})") from None
    module = get(saved["experiment"])
    figures.style()
    doc = Document(f"{module.TITLE} (paper Sec. {module.SECTION})")
    doc.add(Paragraph(_provenance(saved, (folder / "recordings").is_dir())))
    if saved.get("failed"):
        doc.add(
            Paragraph(
                "**Failed seeds, left out of every figure below:** "
                + "; ".join(f"seed {s}: {e}" for s, e in saved["failed"].items())
            )
        )
    module.report(doc, saved, folder)
    doc.add(
        Heading("Configuration and versions"),
        Paragraph(
            "The simulation of the first seed (the others change `seed` only) and the mapping methods, as "
            "`platoon-slam` configuration (every other setting at its default, `platoon-slam config dump`):"
        ),
        Code(json.dumps(saved["configuration"], indent=2), "json"),
        Code("\n".join(f"{k}: {v}" for k, v in saved["versions"].items())),
    )
    return doc.write(folder)


def _provenance(saved: dict, kept_recordings: bool) -> str:
    """The report's first line: which seeds, how long, where, and what the numbers below are."""
    n, workers = len(saved["seeds"]), saved["workers"]
    where = "in one process" if workers <= 1 else f"on {workers} worker processes"
    spread = (
        "Mean ± standard deviation over the seeds." if n > 1 else "One seed: each figure is its value, with no spread."
    )
    kept = " Each seed's recording is in `recordings/`." if kept_recordings else ""
    return (
        f"{n} seed{'' if n == 1 else 's'} ({', '.join(map(str, saved['seeds']))}), {saved['seconds']:.0f} s "
        f"{where}, {saved['date']}. {spread}{kept}"
    )


def write_index(folder: Path | str, names: list[str]) -> tuple[Path, Path]:
    """The index of `experiment all`: each experiment's headline figures beside the paper's."""
    from .document import Document, Paragraph, Table

    folder = Path(folder)
    rows, links = [], []
    for name in names:
        saved = json.loads((folder / name / RESULTS).read_text())
        rows += [[label, ours, paper] for label, ours, paper in get(name).headline(saved)]
        links.append(f"`{name}/report.html` ({len(saved['seeds'])} seeds, {saved['seconds']:.0f} s)")
    doc = Document("The paper's experiments (Sec. 4), reproduced in simulation")
    doc.add(
        Table(["figure", "ours (mean ± std over seeds)", "the paper"], rows),
        Paragraph("Each experiment's full report: " + "; ".join(links) + "."),
    )
    return doc.write(folder)


def versions() -> dict:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for package in ("platoon-slam", "numpy", "scipy", "gtsam", "rosbags", "trimesh", "matplotlib"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


def mean_std(values, digits: int = 3) -> str:
    """'mean ± std' of the finite values, the value alone if there is one (one seed has no
    spread to show), '—' if none."""
    import numpy as np

    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return "—"
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"
