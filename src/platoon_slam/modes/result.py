"""What every mode returns: the data set it mapped, which mode, the mode's own estimate and the
inputs its outputs are written with. `outputs.write` takes it, whatever the mode."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..datasets import Dataset

PLATOON, SINGLE_ROBOT, STOP_AND_GO, COOPERATIVE = "platoon", "single robot 2D", "stop and go 3D", "cooperative 2D"


@dataclass
class MapResult:
    dataset: Dataset
    mode: str  # one of the names above: recorded in the map folder's manifest and summary
    estimate: Any  # the mode's record: MappingResult, ScanMap, StopAndGoMap or Localisation
    inputs: Any = None  # what the mode read that its outputs also need (the log, the scans, the data set)
