"""GTSAM pose-graph optimisation: a known optimum, and published optima of real benchmarks."""

import os
from pathlib import Path

import numpy as np
import pytest

from platoon_slam.datasets.g2o import Edge2D, PoseGraph2D, read_2d
from platoon_slam.errors import RecordingError
from platoon_slam.geometry import se2
from platoon_slam.graph.pose_graph import optimize_2d, sesync_objective_2d

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
G2O = SHARED / "g2o"
needs_data = pytest.mark.skipif(not (G2O / "CSAIL.g2o").is_file(), reason=f"g2o benchmarks not found in {G2O}")


def test_consistent_loop_is_recovered_exactly():
    truth = {k: np.array([np.cos(k * np.pi / 4) * 3, np.sin(k * np.pi / 4) * 3, k * np.pi / 4 + np.pi / 2]) for k in range(8)}
    edges = []
    for i in range(8):
        j = (i + 1) % 8
        rel = se2.to_xytheta(se2.inverse(se2.from_xytheta(*truth[i])) @ se2.from_xytheta(*truth[j]))
        edges.append(Edge2D(i, j, rel, np.diag([100.0, 100.0, 400.0])))
    rng = np.random.default_rng(0)
    guess = {k: v + (rng.normal(0, [0.3, 0.3, 0.1]) if k else 0) for k, v in truth.items()}
    result = optimize_2d(PoseGraph2D(guess, edges))
    for k in truth:
        np.testing.assert_allclose(result[k][:2], truth[k][:2], atol=1e-6)
        assert abs(se2.wrap_angle(result[k][2] - truth[k][2])) < 1e-6
    assert sesync_objective_2d(PoseGraph2D(guess, edges), result) < 1e-9


@needs_data
@pytest.mark.parametrize("name, published", [("CSAIL", 3.170e1), ("manhattan", 6.432e3)])
def test_reaches_the_published_sesync_optimum(name, published):
    graph = read_2d(G2O / f"{name}.g2o")  # no VERTEX lines: initialised from odometry
    result = optimize_2d(graph, sesync_weights=True)
    # Rosen et al. (IJRR 2019) give the optimum to 4 significant digits.
    assert sesync_objective_2d(graph, result) == pytest.approx(published, rel=1e-3)
    assert sesync_objective_2d(graph, graph.poses) > 10 * published


def test_g2o_malformed(tmp_path):
    bad = tmp_path / "bad.g2o"
    bad.write_text("EDGE_SE2 0 1 1.0 0 0 1 0 0 1 0\n")
    with pytest.raises(RecordingError, match=r"bad.g2o:1: EDGE_SE2 needs 11 values"):
        read_2d(bad)
    bad.write_text("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n")
    with pytest.raises(RecordingError, match="3D graph"):
        read_2d(bad)
