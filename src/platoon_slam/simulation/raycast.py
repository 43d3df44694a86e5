"""Ray casting against triangle meshes through Embree (embreex).

Embree works in float32; coordinates are shifted to a local origin near the meshes so that a
kilometre-long world keeps sub-millimetre precision.
"""

from __future__ import annotations

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh


class RayCaster:
    """First-hit distances along rays; ``inf`` where a ray hits nothing within ``max_range``."""

    def __init__(self, meshes: list[trimesh.Trimesh] | trimesh.Trimesh):
        if isinstance(meshes, trimesh.Trimesh):
            meshes = [meshes]
        meshes = [m for m in meshes if len(m.faces)]
        self.empty = not meshes
        self.origin = np.zeros(3) if self.empty else np.mean([m.bounds.mean(axis=0) for m in meshes], axis=0)
        self._scene = rtcore_scene.EmbreeScene()
        for mesh in meshes:
            TriangleMesh(
                scene=self._scene,
                vertices=(mesh.vertices - self.origin).astype(np.float32),
                indices=mesh.faces.astype(np.int32),
            )

    def cast(
        self, origins: np.ndarray, directions: np.ndarray, max_range: float = 1e4
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return (distances, cos_incidence) for unit ``directions``; misses give (inf, 0)."""
        n = len(origins)
        if self.empty or n == 0:
            return np.full(n, np.inf), np.zeros(n)
        res = self._scene.run(
            np.ascontiguousarray(origins - self.origin, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            dists=np.full(n, max_range, dtype=np.float32),
            output=1,
        )
        hit = res["geomID"] >= 0
        dist = np.where(hit, res["tfar"].astype(np.float64), np.inf)
        # Embree's geometric normal Ng is unnormalised; translation does not change it.
        ng = res["Ng"]
        norm = np.linalg.norm(ng, axis=1)
        cos_inc = np.where(hit, np.abs(np.einsum("ij,ij->i", ng, directions)) / np.maximum(norm, 1e-30), 0.0)
        return dist, cos_inc

    def distances(self, origins, directions, max_range: float = 1e4) -> np.ndarray:
        return self.cast(origins, directions, max_range)[0]


def cast_all(casters: list[RayCaster], origins, directions, max_range: float):
    """Nearest hit over several scenes (the static world and the moving robots)."""
    best_d = np.full(len(origins), np.inf)
    best_c = np.zeros(len(origins))
    for caster in casters:
        d, c = caster.cast(origins, directions, max_range)
        closer = d < best_d
        best_d[closer] = d[closer]
        best_c[closer] = c[closer]
    return best_d, best_c
