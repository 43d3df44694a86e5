"""Tube and cave meshes made as another program would, not by the project's world generators:
a cross-section swept along a curve (rings of vertices joined into quads), capped at both ends,
boulders cut out of the free space by a boolean difference (manifold)."""

from __future__ import annotations

import numpy as np
import trimesh


def _section(width: float, height: float, n: int = 24) -> np.ndarray:
    """A flat floor and an elliptic arch in the (across, up) plane."""
    t = np.linspace(0.0, np.pi, n)
    arch = np.column_stack([0.5 * width * np.cos(t), height * np.sin(t)])
    floor = np.column_stack([np.linspace(-0.5 * width, 0.5 * width, 8)[1:-1], np.zeros(6)])
    return np.vstack([arch, floor])


def swept_tube(floor_line, widths, heights, boulders=()) -> trimesh.Trimesh:
    """A closed tube over ``floor_line`` ((N, 3): the floor's middle) whose section at each point
    is ``widths[k]`` wide and ``heights[k]`` high; ``boulders`` are (x, y, z, radius) spheres."""
    line = np.asarray(floor_line, float)
    tangent = np.gradient(line[:, :2], axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    left = np.column_stack([-tangent[:, 1], tangent[:, 0], np.zeros(len(line))])
    rings = np.array(
        [
            c + s[:, :1] * side + s[:, 1:] * [0.0, 0.0, 1.0]
            for c, side, s in ((c, side, _section(w, h)) for c, side, w, h in zip(line, left, widths, heights))
        ]
    )
    n, k = rings.shape[:2]
    faces = []
    for i in range(n - 1):
        for j in range(k):
            a, b = i * k + j, i * k + (j + 1) % k
            faces += [[a, b, b + k], [a, b + k, a + k]]
    ends = n * k
    for j in range(k):  # fans to each end ring's centre
        faces += [[ends, (j + 1) % k, j], [ends + 1, (n - 1) * k + j, (n - 1) * k + (j + 1) % k]]
    vertices = np.vstack([rings.reshape(-1, 3), rings[0].mean(axis=0), rings[-1].mean(axis=0)])
    tube = trimesh.Trimesh(vertices, np.array(faces))
    trimesh.repair.fix_normals(tube)
    assert tube.is_watertight, "the swept tube must be closed"
    if not boulders:
        return tube
    rocks = [trimesh.creation.icosphere(2, r).apply_translation([x, y, z]) for x, y, z, r in boulders]
    return trimesh.boolean.difference([tube, *rocks], engine="manifold")  # rock is not free space
