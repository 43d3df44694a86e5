"""An open, flat sand area for calibration experiments (paper Sec. 4.2): a rippled plane."""

from __future__ import annotations

import numpy as np
import trimesh

from ...config import SandpitWorld
from ...geometry.polyline import resample_polyline
from .base import World

GRID = 0.25


def generate(cfg: SandpitWorld, seed: int) -> World:
    rng = np.random.default_rng([seed, 0x5A9D])
    half = cfg.size / 2
    ticks = np.arange(-half, half + 1e-9, GRID)
    gx, gy = np.meshgrid(ticks, ticks, indexing="ij")
    gz = cfg.ripple_amplitude * rng.standard_normal(gx.shape)
    verts = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    n = len(ticks)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    faces = np.concatenate([np.column_stack([a, a + n, a + n + 1]), np.column_stack([a, a + n + 1, a + 1])])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if cfg.rectangle is not None:  # a loop, anticlockwise from the middle of its bottom side
        hx, hy = cfg.rectangle[0] / 2, cfg.rectangle[1] / 2
        corners = np.array([[0.0, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
        loop = resample_polyline(corners, 0.05, closed=True)
        centreline = np.column_stack([loop, np.zeros(len(loop))])
    else:
        run = min(cfg.path_length, cfg.size - 2.0)
        x = np.linspace(-run / 2, run / 2, int(run / 0.05) + 1)
        centreline = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    spec = {"type": "sandpit", "seed": seed, **cfg.model_dump(mode="json", exclude={"seed", "type"})}
    return World("sandpit", mesh, centreline, cfg.rectangle is not None, "sand", spec, [], {"size_m": cfg.size})
