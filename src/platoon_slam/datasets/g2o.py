"""g2o pose-graph files (2D: VERTEX_SE2 / EDGE_SE2), as used by the SLAM benchmarks.

Edges carry the measured relative pose and its information matrix (upper triangle, row by
row). Files without vertices are initialised by chaining the odometry edges (j = i + 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..geometry import se2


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


def _upper_to_full(values: list[float], n: int) -> np.ndarray:
    m = np.zeros((n, n))
    m[np.triu_indices(n)] = values
    return m + np.triu(m, 1).T


def read_2d(path: Path | str) -> PoseGraph2D:
    path = Path(path)
    poses, edges = {}, []
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise RecordingError(f"{path}: cannot read g2o file ({err.strerror})") from None
    for number, line in enumerate(lines, start=1):
        f = line.split()
        if not f:
            continue
        try:
            if f[0] == "VERTEX_SE2":
                poses[int(f[1])] = np.array(list(map(float, f[2:5])))
            elif f[0] == "EDGE_SE2":
                if len(f) != 12:
                    raise RecordingError(f"{path}:{number}: EDGE_SE2 needs 11 values, found {len(f) - 1}")
                edges.append(Edge2D(int(f[1]), int(f[2]), np.array(list(map(float, f[3:6]))),
                                    _upper_to_full(list(map(float, f[6:12])), 3)))
            elif f[0].startswith(("VERTEX_SE3", "EDGE_SE3")):
                raise RecordingError(f"{path}:{number}: a 3D graph ({f[0]}); read_2d reads 2D graphs")
        except ValueError:
            raise RecordingError(f"{path}:{number}: a field is not a number") from None
    if not edges:
        raise RecordingError(f"{path}: no EDGE_SE2 lines")
    if not poses:
        poses = _chain_odometry(edges)
    return PoseGraph2D(poses, edges)


def _chain_odometry(edges: list[Edge2D]) -> dict[int, np.ndarray]:
    """Initial poses by composing the edges i -> i+1 from the first vertex."""
    odometry = {e.i: e for e in edges if e.j == e.i + 1}
    start = min(min(e.i for e in edges), min(e.j for e in edges))
    poses = {start: np.zeros(3)}
    k, T = start, np.eye(3)
    while k in odometry:
        T = T @ se2.from_xytheta(*odometry[k].measurement)
        k += 1
        poses[k] = se2.to_xytheta(T)
    return poses
