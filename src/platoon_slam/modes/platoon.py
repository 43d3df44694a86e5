"""The platoon mode: a recording of the lead and follower (a ROS bag) mapped cycle by cycle as the
paper's Sec. 3 does (mapper/)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from ..config import MappingConfig
from ..datasets import Dataset
from ..mapper import map_recording
from ..progress import Progress, silent
from .result import PLATOON, MapResult


def run(
    dataset: Dataset,
    cfg: MappingConfig,
    progress: Progress = silent,
    checkpoints: Optional[Path] = None,
    resume: bool = False,
) -> MapResult:
    """Map the recording; with ``checkpoints``, keep (and with ``resume``, carry on from) a checkpoint there."""
    result = map_recording(dataset.path, cfg, checkpoints=checkpoints, resume=resume, progress=progress)
    return MapResult(dataset, PLATOON, result)
