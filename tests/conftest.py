import numpy as np
import pytest
import trimesh

from platoon_slam.config import LaserConfig, SimulationConfig, validate
from platoon_slam.simulation.worlds import World


def exact_laser() -> LaserConfig:
    return LaserConfig(noise="none", dropout_probability=0.0, mixed_pixel_probability=0.0, range_resolution=0.0)


def plane_world(slope_deg: float = 0.0, material: str = "sand", extra: list | None = None, size: float = 30.0) -> World:
    """A flat (or tilted about y: rising toward +x) floor, optionally with extra meshes."""
    floor = trimesh.creation.box(
        extents=(size, size, 0.1), transform=trimesh.transformations.translation_matrix((0, 0, -0.05))
    )
    floor.apply_transform(trimesh.transformations.rotation_matrix(np.radians(-slope_deg), [0, 1, 0]))
    mesh = trimesh.util.concatenate([floor, *(extra or [])])
    x = np.linspace(-size / 3, size / 3, 400)
    centreline = np.column_stack([x, np.zeros_like(x), x * np.tan(np.radians(slope_deg))])
    return World("plane", mesh, centreline, False, material, {"type": "plane"})


METHODS = ("odometry", "platoon", "platoon-icp", "graph")


def map_by_every_method(recording, tmp_path_factory) -> dict:
    """method -> (its MappingResult, the folder written, evaluate's report against the truth)."""
    from platoon_slam.config import MappingConfig
    from platoon_slam.evaluation.report import evaluate
    from platoon_slam.mapper import map_recording
    from platoon_slam.outputs.platoon import write_outputs

    out = {}
    for method in METHODS:
        folder = tmp_path_factory.mktemp(method)
        result = map_recording(recording, MappingConfig(method=method))
        write_outputs(result, folder)
        out[method] = (result, folder, evaluate(recording, folder))
    return out


@pytest.fixture
def small_config() -> SimulationConfig:
    return validate({"world": {"type": "sandpit", "path_length": 6.0}, "platoon": {"cycles": 2}})
