"""GTSAM pose-graph optimisation: known optima, published optima of real benchmarks, and g2o
files written and read back (by our reader and by GTSAM's)."""

import os
from pathlib import Path

import gtsam
import numpy as np
import pytest
from typer.testing import CliRunner

from platoon_slam.cli import app
from platoon_slam.datasets import g2o
from platoon_slam.datasets.g2o import Edge2D, Edge3D, PoseGraph2D, PoseGraph3D, read_2d
from platoon_slam.errors import RecordingError
from platoon_slam.geometry import rotations, se2, se3
from platoon_slam.graph.pose_graph import g2o_chi2, optimize, sesync_objective

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
G2O = SHARED / "g2o"
needs_data = pytest.mark.skipif(not (G2O / "CSAIL.g2o").is_file(), reason=f"g2o benchmarks not found in {G2O}")


def test_consistent_loop_is_recovered_exactly():
    truth = {
        k: np.array([np.cos(k * np.pi / 4) * 3, np.sin(k * np.pi / 4) * 3, k * np.pi / 4 + np.pi / 2]) for k in range(8)
    }
    edges = []
    for i in range(8):
        j = (i + 1) % 8
        rel = se2.to_xytheta(se2.inverse(se2.from_xytheta(*truth[i])) @ se2.from_xytheta(*truth[j]))
        edges.append(Edge2D(i, j, rel, np.diag([100.0, 100.0, 400.0])))
    rng = np.random.default_rng(0)
    guess = {k: v + (rng.normal(0, [0.3, 0.3, 0.1]) if k else 0) for k, v in truth.items()}
    result = optimize(PoseGraph2D(guess, edges)).poses
    for k in truth:
        np.testing.assert_allclose(result[k][:2], truth[k][:2], atol=1e-6)
        assert abs(se2.wrap_angle(result[k][2] - truth[k][2])) < 1e-6
    assert sesync_objective(PoseGraph2D(guess, edges), result) < 1e-9


@needs_data
@pytest.mark.parametrize("name, published", [("CSAIL", 3.170e1), ("manhattan", 6.432e3)])
def test_reaches_the_published_sesync_optimum(name, published):
    graph = read_2d(G2O / f"{name}.g2o")  # no VERTEX lines: initialised from odometry
    result = optimize(graph, "sesync").poses
    # Rosen et al. (IJRR 2019) give the optimum to 4 significant digits.
    assert sesync_objective(graph, result) == pytest.approx(published, rel=1e-3)
    assert sesync_objective(graph, graph.poses) > 10 * published


def test_g2o_malformed(tmp_path):
    bad = tmp_path / "bad.g2o"
    bad.write_text("EDGE_SE2 0 1 1.0 0 0 1 0 0 1 0\n")
    with pytest.raises(RecordingError, match=r"bad.g2o:1: EDGE_SE2 needs 11 values"):
        read_2d(bad)
    bad.write_text("EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 " + " ".join(["1"] * 21) + "\n")
    with pytest.raises(RecordingError, match="3D graph"):
        read_2d(bad)


def _torus_like(n: int = 24, seed: int = 0):
    """A consistent 3D loop (a helix closing on itself): every edge measures the true relative
    pose, so the optimum is the truth and both objectives are zero there."""
    rng = np.random.default_rng(seed)
    truth = {
        k: se3.from_rt(
            rotations.from_rpy(0.3 * np.sin(k), 0.2 * np.cos(k), 2 * np.pi * k / n),
            (5 * np.cos(2 * np.pi * k / n), 5 * np.sin(2 * np.pi * k / n), np.sin(3 * k / n)),
        )
        for k in range(n)
    }
    info = np.diag([50.0, 60.0, 70.0, 900.0, 1000.0, 1100.0])
    info[0, 4] = info[4, 0] = 5.0  # a translation-rotation term: the order of the blocks matters
    pairs = [(k, (k + 1) % n) for k in range(n)] + [(0, n // 2), (3, n - 3)]
    edges = [Edge3D(i, j, se3.inverse(truth[i]) @ truth[j], info) for i, j in pairs]
    guess = {
        k: T @ se3.exp(np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 0.2, 3)])) if k else T
        for k, T in truth.items()
    }
    return truth, PoseGraph3D(guess, edges)


@pytest.mark.parametrize("start", ["file", "chordal"])
def test_consistent_3d_graph_is_recovered_exactly(start):
    truth, graph = _torus_like()
    assert g2o_chi2(graph, truth) < 1e-20 and sesync_objective(graph, truth) < 1e-20
    assert g2o_chi2(graph, graph.poses) > 1.0
    for weights in ("file", "sesync"):
        result = optimize(graph, weights, start).poses
        for k, T in truth.items():
            np.testing.assert_allclose(result[k], T, atol=1e-6)


def test_g2o_chi2_uses_the_half_angle_quaternion_error():
    """One edge, a known rotation error: g2o's error is the quaternion's vector part."""
    angle, info = 0.1, np.diag([1.0, 1.0, 1.0, 4.0, 4.0, 4.0])
    graph = PoseGraph3D(
        {0: np.eye(4), 1: se3.from_rt(rotations.rot_z(angle), (1.0, 0.0, 0.0))},
        [Edge3D(0, 1, se3.from_rt(np.eye(3), (1.0, 0.0, 0.0)), info)],
    )
    assert g2o_chi2(graph, graph.poses) == pytest.approx(4.0 * np.sin(angle / 2) ** 2, rel=1e-12)
    # SE-Sync: kappa = 3 / (2 tr(I_RR^-1)) = 2; |R_z(a) - I|_F^2 = 4 (1 - cos a); tau |0|^2.
    assert sesync_objective(graph, graph.poses) == pytest.approx(2.0 * 4 * (1 - np.cos(angle)), rel=1e-12)


def test_g2o_files_round_trip_through_our_reader_and_gtsams(tmp_path):
    truth, graph = _torus_like()
    path = g2o.write(tmp_path / "loop.g2o", graph, truth)
    back = g2o.read(path)
    assert back.dim == 3 and len(back.edges) == len(graph.edges) and not back.chained
    for k, T in truth.items():
        np.testing.assert_allclose(back.poses[k], T, atol=1e-8)
    for a, b in zip(graph.edges, back.edges):
        assert (a.i, a.j) == (b.i, b.j)
        np.testing.assert_allclose(b.measurement, a.measurement, atol=1e-8)
        np.testing.assert_allclose(b.information, a.information, rtol=1e-8)
    factors, values = gtsam.readG2o(str(path), True)  # an independent reader of the format
    assert values.size() == len(truth) and factors.size() == len(graph.edges)
    for k, T in truth.items():
        np.testing.assert_allclose(values.atPose3(k).matrix(), T, atol=1e-8)
    flat = PoseGraph2D(
        {0: np.zeros(3), 1: np.array([1.0, 2.0, 0.5])}, [Edge2D(0, 1, np.array([1.0, 2.0, 0.5]), np.eye(3))]
    )
    factors, values = gtsam.readG2o(str(g2o.write(tmp_path / "flat.g2o", flat, flat.poses)), False)
    assert values.atPose2(1).theta() == pytest.approx(0.5) and factors.size() == 1


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 " + " ".join(["1"] * 21),
            r":2: EDGE_SE3:QUAT in a 2D graph",
        ),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 2\n", r":1: the quaternion's norm is 2, not 1"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n", r": edges reach vertex 7"),
        ("EDGE_SE2 0 1 1 nan 0 1 0 0 1 0 1\n", r":1: EDGE_SE2 has a value that is not finite"),
        ("EDGE_SE2 0 1 1 x 0 1 0 0 1 0 1\n", r":1: a field of EDGE_SE2 is not a number"),
        ("VERTEX_SE2 0 0 0 0\n", r": no EDGE_SE2 or EDGE_SE3:QUAT lines"),
    ],
)
def test_malformed_g2o_files_are_named_with_their_line(tmp_path, text, message):
    bad = tmp_path / "bad.g2o"
    bad.write_text(text)
    with pytest.raises(RecordingError, match="bad.g2o" + message):
        g2o.read(bad)


def test_binary_g2o_file_is_refused(tmp_path):
    bad = tmp_path / "bad.g2o"
    bad.write_bytes(b"EDGE_SE2 0 1 \xff\xfe\x00")
    with pytest.raises(RecordingError, match="bad.g2o: not a g2o text file"):
        g2o.read(bad)


def test_optimize_command_writes_the_solved_graph(tmp_path):
    truth, graph = _torus_like()
    noisy = g2o.write(tmp_path / "noisy.g2o", graph, graph.poses)
    runner = CliRunner()
    result = runner.invoke(app, ["optimize", str(noisy), "--out", str(tmp_path / "solved.g2o")])
    assert result.exit_code == 0, result.output
    solved = g2o.read(tmp_path / "solved.g2o")
    for k, T in truth.items():
        np.testing.assert_allclose(solved.poses[k], T, atol=1e-6)
    assert "g2o chi-squared" in result.output
    (tmp_path / "bad.g2o").write_text("EDGE_SE2 0 1\n")
    result = runner.invoke(app, ["optimize", str(tmp_path / "bad.g2o"), "--out", str(tmp_path / "x.g2o")])
    assert result.exit_code == 2 and "bad.g2o:1: EDGE_SE2 needs 11 values" in result.output
    assert not (tmp_path / "x.g2o").exists()


@needs_data
def test_parking_garage_chi2_at_the_start_and_at_the_published_optimum():
    """g2o's chi-squared as the data's README states it: 16720.0 at the file's initial guess,
    1.2387 at the optimum (the published solution file, and ours)."""
    graph = g2o.read(G2O / "parking-garage.g2o")
    assert g2o_chi2(graph, graph.poses) == pytest.approx(16720.0, rel=1e-4)
    published = g2o.read(G2O / "parking-garage_optimized.g2o")
    assert g2o_chi2(graph, published.poses) == pytest.approx(1.2387, rel=1e-3)
    assert g2o_chi2(graph, optimize(graph, "file").poses) == pytest.approx(1.2387, rel=1e-3)


@needs_data
@pytest.mark.parametrize(
    "name, published",
    [("ais2klinik", 1.885e2), ("parking-garage", 1.263e0), ("torus3D", 2.423e4), ("cubicle", 7.171e2)],
)
def test_reaches_the_published_sesync_optimum_from_the_chordal_start(name, published):
    graph = g2o.read(G2O / f"{name}.g2o")
    result = optimize(graph, "sesync", "chordal")
    assert sesync_objective(graph, result.poses) == pytest.approx(published, rel=1e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_gtsam_graph_converts_back_to_the_g2o_edges_it_was_built_from(dim):
    from platoon_slam.graph.pose_graph import build, initial_values, to_pose_graph

    rng = np.random.default_rng(dim)
    if dim == 2:
        graph = PoseGraph2D(
            {k: rng.normal(0, 1, 3) for k in range(4)},
            [Edge2D(i, j, rng.normal(0, 1, 3), _spd(rng, 3)) for i, j in ((0, 1), (1, 2), (2, 3), (3, 0))],
        )
    else:
        graph = _torus_like(6)[1]
        graph.edges = [Edge3D(e.i, e.j, e.measurement, _spd(rng, 6)) for e in graph.edges]
    factors = build(graph)
    back = to_pose_graph(factors, initial_values(graph, factors, "file"), {k: k for k in graph.poses})
    assert back.dim == dim and back.skipped == {f"PriorFactorPose{dim}": 1}  # the gauge is no edge
    for e, b in zip(graph.edges, back.edges):
        assert (b.i, b.j) == (e.i, e.j)
        np.testing.assert_allclose(b.measurement, e.measurement, atol=1e-9)
        np.testing.assert_allclose(b.information, e.information, rtol=1e-6, atol=1e-6)


def _spd(rng, n: int) -> np.ndarray:
    a = rng.normal(0, 1, (n, n))
    return a @ a.T + n * np.eye(n)


def test_chordal_start_takes_full_information_matrices(tmp_path):
    # The Intel Research Lab graph as commonly distributed carries full (non-diagonal)
    # information matrices; GTSAM's LAGO refuses them ("assumes diagonal noise model").
    rng = np.random.default_rng(3)
    truth = {
        k: np.array([4 * np.cos(k * np.pi / 10), 4 * np.sin(k * np.pi / 10), k * np.pi / 10 + np.pi / 2])
        for k in range(20)
    }
    edges = []
    for i, j in [(k, k + 1) for k in range(19)] + [(19, 0), (0, 10), (5, 15)]:
        rel = se2.to_xytheta(se2.inverse(se2.from_xytheta(*truth[i])) @ se2.from_xytheta(*truth[j]))
        a = rng.normal(size=(3, 3))
        info = a @ a.T + np.diag([50.0, 50.0, 200.0])  # symmetric, positive definite, off-diagonal terms
        edges.append(Edge2D(i, j, rel + rng.normal(0, [0.02, 0.02, 0.01]), info))
    guess = {k: v + (rng.normal(0, [0.5, 0.5, 0.2]) if k else 0) for k, v in truth.items()}
    graph = PoseGraph2D(guess, edges)
    chordal, start = optimize(graph, start="chordal"), optimize(PoseGraph2D(truth, edges), start="file")
    assert g2o_chi2(graph, chordal.poses) == pytest.approx(g2o_chi2(graph, start.poses), rel=1e-6)
    g2o.write(tmp_path / "full.g2o", graph, graph.poses)
    res = CliRunner().invoke(
        app, ["optimize", str(tmp_path / "full.g2o"), "--start", "chordal", "--out", str(tmp_path / "x.g2o")]
    )
    assert res.exit_code == 0, res.output
