"""Every sweep registered to the one two back as well (registration.two_back): a second
measurement of the lead's heading, checked against the simulator's truth."""

import numpy as np

from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.evaluation.report import associate, ground_truth_poses
from platoon_slam.geometry import rotations, se3
from platoon_slam.mapper import map_recording
from platoon_slam.simulation.run import simulate


def test_every_sweep_registers_to_the_one_two_back_as_truly_as_to_the_last(tmp_path):
    bag = tmp_path / "tube.mcap"
    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 24.0}}), bag)
    result = map_recording(bag, MappingConfig.model_validate({"registration": {"two_back": True}}))
    with Recording(bag) as rec:
        truth = associate(np.array([c.stamp for c in result.cycles]), *ground_truth_poses(rec, "lead"))
    skipped = [t for t, c in enumerate(result.cycles) if c.measured.reg3d_skip is not None]
    assert len(skipped) >= 0.8 * (len(result.cycles) - 2)
    yaw = []
    for t in skipped:
        error = se3.inverse(se3.inverse(truth[t - 2]) @ truth[t]) @ result.cycles[t].measured.reg3d_skip.T
        assert np.linalg.norm(error[:3, 3]) < 0.03
        yaw.append(np.degrees(rotations.to_rpy(error[:3, :3])[2]))
    assert np.sqrt(np.mean(np.square(yaw))) < 0.15  # 0.088 on this run; the single steps' 0.058
    # Off (the default), only a missed panel or sweep asks for it: none on this clean run.
    default = map_recording(bag, MappingConfig())
    assert not any(c.measured.reg3d_skip is not None for c in default.cycles if not c.faults.seed_dead_reckoned)
