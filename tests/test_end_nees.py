"""The end position's NEES: the error and the graph's covariance in the same axes."""

import json

import numpy as np

from platoon_slam.evaluation.report import _end_consistency
from platoon_slam.geometry import se3


def test_the_nees_takes_the_error_in_the_maps_axes_when_the_true_start_is_turned(tmp_path):
    """The map starts heading along x, the truth heading along y from elsewhere; the estimate
    ends 2 m to its left (map +y), where the covariance allows σ 2 m, and 0.1 m along. NEES:
    (2 / 2)² = 1; taken in the truth's axes, the 2 m would fall along x (σ 0.1 m): 400."""
    (tmp_path / "summary.json").write_text(json.dumps({"end_position_covariance_m2": np.diag([0.01, 4, 1]).tolist()}))
    est = np.array([se3.from_xyz_rpy(0, 0, 0, 0, 0, 0), se3.from_xyz_rpy(100, 2, 0, 0, 0, 0)])
    start = se3.from_xyz_rpy(5, -3, 1, 0, 0, np.pi / 2)
    gt = np.array([start, start @ se3.from_xyz_rpy(100, 0, 0, 0, 0, 0)])
    out = _end_consistency(tmp_path, est, gt)
    assert out["end_nees_dof"] == 3
    np.testing.assert_allclose(out["end_nees"], 1.0, rtol=1e-9)
