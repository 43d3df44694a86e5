"""How long jobs say how far they are: one callable, called with the phase they are in, the
work done in it and the work it holds (None where that is not known beforehand, such as an
optimiser's iterations), and optionally a detail ("37 cycles").

A job reports the work it is actually doing, phase by phase, so a bar never sits full while a
later phase runs; the CLI draws each phase as its own bar on stderr.
"""

from __future__ import annotations

from typing import Optional, Protocol


class Progress(Protocol):
    def __call__(self, phase: str, done: float, total: Optional[float], detail: str = "") -> None: ...


def silent(phase: str, done: float, total: Optional[float], detail: str = "") -> None:
    """The default listener: hears nothing."""
