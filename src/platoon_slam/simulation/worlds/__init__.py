"""World generators: one module per world type, chosen by the config's ``type``."""

from __future__ import annotations

from typing import Callable

from ...config import HallwayWorld, LavaTubeWorld, MeshWorld, SandpitWorld
from .base import MaterialPatch, World

__all__ = ["World", "MaterialPatch", "build_world"]


def build_world(cfg, seed: int) -> World:
    """Generate (or load) the world a configuration describes, deterministically from ``seed``."""
    from . import hallway, lava_tube, mesh_world, sandpit

    generators: dict[type, Callable[..., World]] = {
        LavaTubeWorld: lava_tube.generate,
        HallwayWorld: hallway.generate,
        SandpitWorld: sandpit.generate,
        MeshWorld: mesh_world.generate,
    }
    return generators[type(cfg)](cfg, seed)
