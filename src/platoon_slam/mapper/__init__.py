"""The platoon's mapper (paper Sec. 3): ``map_recording`` maps a recording, ``PlatoonMapper``
takes one cycle at a time (cycle.py reads as the paper's steps)."""

from .cycle import PlatoonMapper
from .estimate import CycleEstimate, CycleFaults, CycleMeasurements, CyclePoses, MappingResult, Snapshot
from .run import map_recording

__all__ = [
    "CycleEstimate",
    "CycleFaults",
    "CycleMeasurements",
    "CyclePoses",
    "MappingResult",
    "PlatoonMapper",
    "Snapshot",
    "map_recording",
]
