"""The modes that map a data set, one per kind (`datasets.open` tells them apart): the platoon
(platoon.py: a ROS bag of the lead and follower, through mapper/), one robot's 2D scans with
odometry (single_robot.py: CARMEN, URG-04LX), stop-and-go 3D scans (stop_and_go.py: 3DTK) and
robots measuring each other (cooperative.py: MR.CLAM). Each has ``run(dataset, cfg, progress)``
returning a MapResult (result.py); `run` here picks the one the data set needs."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Optional

from ..config import MappingConfig
from ..datasets import Dataset, Kind
from ..progress import Progress, silent
from .result import MapResult

MODULES = {
    Kind.bag: "platoon",
    Kind.carmen: "single_robot",
    Kind.urg04lx: "single_robot",
    Kind.threedtk: "stop_and_go",
    Kind.mrclam: "cooperative",
}


def run(
    dataset: Dataset,
    cfg: MappingConfig,
    progress: Progress = silent,
    checkpoints: Optional[Path] = None,
    resume: bool = False,
) -> MapResult:
    """Map ``dataset`` in the mode its kind needs; only the platoon mode keeps a checkpoint."""
    mode = importlib.import_module(f"{__name__}.{MODULES[dataset.kind]}")
    if dataset.kind is Kind.bag:
        return mode.run(dataset, cfg, progress, checkpoints, resume)
    return mode.run(dataset, cfg, progress)
