"""Tube and cave meshes made as another program would, not by the project's world generators:
a cross-section swept along a curve (rings of vertices joined into quads), capped at both ends,
boulders cut out of the free space by a boolean difference (manifold)."""

from __future__ import annotations

import numpy as np
import trimesh


def _section(width: float, height: float, n: int = 24, bumps=None) -> np.ndarray:
    """A flat floor and an elliptic arch in the (across, up) plane; ``bumps`` (n,) pushes each
    arch vertex out along its radius (m)."""
    t = np.linspace(0.0, np.pi, n)
    arch = np.column_stack([0.5 * width * np.cos(t), height * np.sin(t)])
    if bumps is not None:
        arch += bumps[:, None] * np.column_stack([np.cos(t), np.sin(t)])
    floor = np.column_stack([np.linspace(-0.5 * width, 0.5 * width, 8)[1:-1], np.zeros(6)])
    return np.vstack([arch, floor])


def swept_tube(floor_line, widths, heights, boulders=(), wall_bumps=None) -> trimesh.Trimesh:
    """A closed tube over ``floor_line`` ((N, 3): the floor's middle) whose section at each point
    is ``widths[k]`` wide and ``heights[k]`` high; ``boulders`` are (x, y, z, radius) spheres;
    ``wall_bumps`` (N, n) pushes the arch's n vertices of each section out (m)."""
    line = np.asarray(floor_line, float)
    tangent = np.gradient(line[:, :2], axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    left = np.column_stack([-tangent[:, 1], tangent[:, 0], np.zeros(len(line))])
    n_arch = 24 if wall_bumps is None else np.shape(wall_bumps)[1]
    sections = [
        _section(w, h, n_arch, None if wall_bumps is None else wall_bumps[k])
        for k, (w, h) in enumerate(zip(widths, heights))
    ]
    rings = np.array([c + s[:, :1] * side + s[:, 1:] * [0.0, 0.0, 1.0] for c, side, s in zip(line, left, sections)])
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


def _smooth_noise(rng, shape, width: int) -> np.ndarray:
    """Unit-σ noise smoothed over ``width`` samples along the first axis (and around the second)."""
    noise = rng.standard_normal(shape)
    kernel = np.hanning(2 * width + 1)
    noise = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), 0, noise)
    if len(shape) > 1:
        noise = np.apply_along_axis(lambda v: np.convolve(v, np.hanning(5), mode="same"), 1, noise)
    return noise / noise.std()


def random_tube(length: float, seed: int, roughness: float = 0.0, spacing: float = 0.1) -> trimesh.Trimesh:
    """A tube as a cave surveyor's mesh tool might give it: a random winding floor line with
    bends down to 5 m radius, random sections 2-4 m wide and 1.8-3 m high along it, the walls
    rough by ``roughness`` (σ, m; 0: smooth), a flat floor (sand, as the benchmark sets it)."""
    rng = np.random.default_rng(seed)
    s = np.arange(0.0, length, spacing)
    heading = np.zeros_like(s)
    for _ in range(4):  # a few random wavelengths of curvature
        wave = rng.uniform(15.0, 60.0)
        heading += rng.uniform(0.2, 0.5) * np.sin(2 * np.pi * s / wave + rng.uniform(0, 2 * np.pi))
    tightest = np.abs(np.gradient(heading, spacing)).max()  # 1/m
    heading *= min(1.0, 1.0 / (5.0 * tightest))  # bends no tighter than 5 m: the inner wall does not fold
    xy = np.cumsum(spacing * np.column_stack([np.cos(heading), np.sin(heading)]), axis=0)
    z = 0.02 * s + 0.5 * np.sin(2 * np.pi * s / rng.uniform(40.0, 90.0))
    line = np.column_stack([xy, z])
    widths = 3.0 + 0.9 * np.tanh(_smooth_noise(rng, (len(s),), 60))
    heights = 2.4 + 0.5 * np.tanh(_smooth_noise(rng, (len(s),), 50))
    bumps = roughness * _smooth_noise(rng, (len(s), 40), 3) if roughness > 0 else None
    return swept_tube(line, widths, heights, wall_bumps=bumps)
