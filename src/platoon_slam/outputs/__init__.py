"""What a mapping run leaves: each mode's map folder (platoon.py, single_robot.py, stop_and_go.py,
cooperative.py write them; `write` here picks the writer a MapResult needs, map_folder.py reads any
kind back), the figures in it (figures.py) and the other tools' formats (export.py)."""

from __future__ import annotations

from pathlib import Path

from ..modes.result import COOPERATIVE, PLATOON, SINGLE_ROBOT, STOP_AND_GO, MapResult


def write(result: MapResult, out: Path | str, overwrite: bool = False) -> dict[str, Path]:
    """The map folder of any mode's result; another run's outputs in ``out`` are refused, or
    replaced with ``overwrite``. Returns the files written, by role."""
    from . import cooperative, platoon, single_robot, stop_and_go

    source = result.dataset.path
    if result.mode == PLATOON:
        return platoon.write_outputs(result.estimate, out, overwrite, source=str(source))
    if result.mode == SINGLE_ROBOT:
        return single_robot.write_outputs(result.estimate, result.inputs, out, overwrite=overwrite)
    if result.mode == STOP_AND_GO:
        return stop_and_go.write_outputs(result.estimate, result.inputs, source, out, overwrite)
    if result.mode == COOPERATIVE:
        return cooperative.write_outputs(result.estimate, result.inputs, out, overwrite)
    raise ValueError(f"no writer for the mode {result.mode!r}")


def summary(result: MapResult) -> dict:
    """The result's summary.json, as `write` writes it."""
    from . import cooperative, platoon, single_robot, stop_and_go

    if result.mode == PLATOON:
        return platoon.summary(result.estimate)
    if result.mode == SINGLE_ROBOT:
        return single_robot.summary(result.estimate, result.inputs)
    if result.mode == STOP_AND_GO:
        return stop_and_go.summary(result.estimate, result.dataset.path)
    if result.mode == COOPERATIVE:
        return cooperative.summary(result.estimate, result.inputs)
    raise ValueError(f"no summary for the mode {result.mode!r}")
