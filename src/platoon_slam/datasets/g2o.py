"""g2o pose-graph files, as used by the SLAM benchmarks: 2D (VERTEX_SE2 / EDGE_SE2) and 3D
(VERTEX_SE3:QUAT / EDGE_SE3:QUAT).

Edges carry the measured relative pose and its information matrix (upper triangle, row by
row), in g2o's order: [x, y, theta] in 2D, [x, y, z, qx, qy, qz] in 3D (the rotation as the
vector part of a unit quaternion). Files without vertices are initialised by chaining the
odometry edges (j = i + 1). Other lines (FIX, landmarks, parameters) are counted and skipped.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Union

import numpy as np

from ..errors import RecordingError
from ..formats import atomic
from ..geometry import rotations, se2, se3

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Edge2D:
    i: int
    j: int
    measurement: np.ndarray  # [dx, dy, dtheta]
    information: np.ndarray  # (3,3), order x, y, theta


@dataclass
class PoseGraph2D:
    poses: dict[int, np.ndarray]  # id -> [x, y, theta] (initial guess)
    edges: list[Edge2D]
    skipped: dict[str, int] = field(default_factory=dict)  # line tag -> lines not read
    chained: bool = False  # no VERTEX lines: ``poses`` chained from the odometry edges
    dim = 2


@dataclass(frozen=True)
class Edge3D:
    i: int
    j: int
    measurement: np.ndarray  # (4,4) T_i_j
    information: np.ndarray  # (6,6), g2o's order: translation, quaternion vector part


@dataclass
class PoseGraph3D:
    poses: dict[int, np.ndarray]  # id -> (4,4) T_world_i (initial guess)
    edges: list[Edge3D]
    skipped: dict[str, int] = field(default_factory=dict)
    chained: bool = False
    dim = 3


PoseGraph = Union[PoseGraph2D, PoseGraph3D]
_FIELDS = {"VERTEX_SE2": 4, "EDGE_SE2": 11, "VERTEX_SE3:QUAT": 8, "EDGE_SE3:QUAT": 30}


def _upper_to_full(values: list[float], n: int) -> np.ndarray:
    m = np.zeros((n, n))
    m[np.triu_indices(n)] = values
    return m + np.triu(m, 1).T


def _pose3(values: list[float], path: Path, number: int) -> np.ndarray:
    x, y, z, qx, qy, qz, qw = values
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not 0.9 < norm < 1.1:
        raise RecordingError(f"{path}:{number}: the quaternion's norm is {norm:.3g}, not 1")
    return se3.from_rt(rotations.from_quaternion(np.array([qx, qy, qz, qw]) / norm), (x, y, z))


def read(path: Path | str) -> PoseGraph:
    """The pose graph in a g2o file, 2D or 3D as its lines say (one kind per file)."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8", errors="strict") as f:
            lines = f.read().splitlines()
    except OSError as err:
        raise RecordingError(f"{path}: cannot read g2o file ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise RecordingError(f"{path}: not a g2o text file (byte {err.start} is not text)") from None
    poses: dict[int, np.ndarray] = {}
    edges: list = []
    skipped: dict[str, int] = {}
    kind = None
    for number, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        tag = fields[0]
        if tag not in _FIELDS:
            skipped[tag] = skipped.get(tag, 0) + 1
            continue
        kind = _kind(fields, kind, path, number)
        ids, values = _numbers(fields, path, number)
        if tag.startswith("VERTEX"):
            poses[ids[0]] = np.array(values) if tag == "VERTEX_SE2" else _pose3(values, path, number)
        else:
            edges.append(_edge(tag, ids, values, path, number))
    if not edges:
        raise RecordingError(f"{path}: no EDGE_SE2 or EDGE_SE3:QUAT lines")
    if skipped:
        log.info("%s: lines skipped (not poses or pose edges): %s", path, skipped)
    graph: PoseGraph = PoseGraph2D(poses, edges, skipped) if kind == 2 else PoseGraph3D(poses, edges, skipped)
    _check_ids(graph, path)
    return graph


def _kind(f: list[str], kind: int | None, path: Path, number: int) -> int:
    """The graph's dimension (2 or 3) with this line, which must have the same and its fields."""
    tag = f[0]
    dim = 2 if tag.endswith("SE2") else 3
    if kind is not None and dim != kind:
        raise RecordingError(f"{path}:{number}: {tag} in a {kind}D graph (2D and 3D lines mixed)")
    if len(f) - 1 != _FIELDS[tag]:
        raise RecordingError(f"{path}:{number}: {tag} needs {_FIELDS[tag]} values, found {len(f) - 1}")
    return dim


def _edge(tag: str, ids: list[int], values: list[float], path: Path, number: int) -> Edge2D | Edge3D:
    if tag == "EDGE_SE2":
        return Edge2D(ids[0], ids[1], np.array(values[:3]), _upper_to_full(values[3:], 3))
    return Edge3D(ids[0], ids[1], _pose3(values[:7], path, number), _upper_to_full(values[7:], 6))


def _numbers(f: list[str], path: Path, number: int) -> tuple[list[int], list[float]]:
    """A pose or edge line's ids and values, all finite."""
    tag = f[0]
    try:
        ids, values = (
            [int(v) for v in f[1 : 3 if tag.startswith("EDGE") else 2]],
            [float(v) for v in f[3 if tag.startswith("EDGE") else 2 :]],
        )
    except ValueError:
        raise RecordingError(f"{path}:{number}: a field of {tag} is not a number") from None
    if not all(map(math.isfinite, values)):
        raise RecordingError(f"{path}:{number}: {tag} has a value that is not finite")
    return ids, values


def read_2d(path: Path | str) -> PoseGraph2D:
    graph = read(path)
    if not isinstance(graph, PoseGraph2D):
        raise RecordingError(f"{path}: a 3D graph (EDGE_SE3:QUAT); read_2d reads 2D graphs")
    return graph


def _check_ids(graph: PoseGraph, path: Path) -> None:
    """Every edge's ends are vertices: from the file, or chained from the odometry edges."""
    if not graph.poses:
        graph.poses, graph.chained = chain_odometry(graph), True
    missing = sorted({k for e in graph.edges for k in (e.i, e.j)} - set(graph.poses))
    if missing:
        raise RecordingError(
            f"{path}: edges reach vertex {missing[0]} ({len(missing)} such), which has no VERTEX line "
            "and no chain of odometry edges (i -> i+1) from the first vertex"
        )


def chain_odometry(graph: PoseGraph) -> dict[int, np.ndarray]:
    """Initial poses by composing the edges i -> i+1 from the first vertex."""
    odometry = {e.i: e for e in graph.edges if e.j == e.i + 1}
    start = min(min(e.i for e in graph.edges), min(e.j for e in graph.edges))
    step: Callable[[Any], np.ndarray]
    pose_of: Callable[[np.ndarray], np.ndarray]
    if graph.dim == 2:
        step, pose_of = (lambda e: se2.from_xytheta(*e.measurement)), se2.to_xytheta
    else:
        step, pose_of = (lambda e: e.measurement), (lambda T: T.copy())
    k, T = start, np.eye(graph.dim + 1)
    poses = {start: pose_of(T)}
    while k in odometry:
        T = T @ step(odometry[k])
        k += 1
        poses[k] = pose_of(T)
    return poses


def _format_pose3(T: np.ndarray) -> str:
    q = rotations.to_quaternion(T[:3, :3])  # x, y, z, w
    return " ".join(f"{v:.9g}" for v in (*T[:3, 3], *q))


def _upper(m: np.ndarray) -> str:
    return " ".join(f"{v:.9g}" for v in m[np.triu_indices(len(m))])


def write(path: Path | str, graph: PoseGraph, poses: dict[int, np.ndarray]) -> Path:
    """The graph with ``poses`` as its vertices (same ids, the edges as read), in g2o's format."""
    path = Path(path)
    out = []
    for k in sorted(poses):
        if graph.dim == 2:
            out.append(f"VERTEX_SE2 {k} " + " ".join(f"{v:.9g}" for v in poses[k]))
        else:
            out.append(f"VERTEX_SE3:QUAT {k} {_format_pose3(poses[k])}")
    for e in graph.edges:
        if graph.dim == 2:
            out.append(
                f"EDGE_SE2 {e.i} {e.j} " + " ".join(f"{v:.9g}" for v in e.measurement) + " " + _upper(e.information)
            )
        else:
            out.append(f"EDGE_SE3:QUAT {e.i} {e.j} {_format_pose3(e.measurement)} {_upper(e.information)}")
    atomic.write_text(path, "\n".join(out) + "\n")
    return path
