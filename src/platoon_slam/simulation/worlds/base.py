"""The World record shared by every world generator, and its ground-truth export."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh

from ...errors import WorldError
from ...formats import atomic
from ..raycast import RayCaster


@dataclass
class MaterialPatch:
    """A disc of floor with its own material (rocks, rubble) over the world's default."""

    x: float
    y: float
    radius: float
    material: str


@dataclass
class World:
    """Static geometry plus the ground truth a generator knows about it.

    ``centreline`` is the (N,3) floor-level path the platoon follows (a loop when ``closed``);
    ``spec`` is the JSON-serialisable description that regenerates the world.
    """

    name: str
    mesh: trimesh.Trimesh
    centreline: np.ndarray
    closed: bool
    default_material: str
    spec: dict
    patches: list[MaterialPatch] = field(default_factory=list)
    facts: dict = field(default_factory=dict)  # measured dimensions (widths, heights, ...)
    start_yaw: float | None = None  # the robots' initial heading; default: along the path

    @cached_property
    def caster(self) -> RayCaster:
        return RayCaster(self.mesh)

    @property
    def length(self) -> float:
        """Length of the centreline, including the closing segment of a loop."""
        pts = self.centreline
        if self.closed:
            pts = np.vstack([pts, pts[:1]])
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())

    def material_at(self, x: float, y: float) -> str:
        for patch in self.patches:
            if (x - patch.x) ** 2 + (y - patch.y) ** 2 <= patch.radius**2:
                return patch.material
        return self.default_material

    def floor_heights(self, xy: np.ndarray, z_above: np.ndarray | float) -> np.ndarray:
        """Floor height under each (x, y), cast down from ``z_above`` (a point in free space)."""
        xy = np.atleast_2d(xy)
        origins = np.column_stack([xy, np.broadcast_to(z_above, len(xy))])
        down = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        dist = self.caster.distances(origins, down, max_range=20.0)
        return origins[:, 2] - dist

    def export(self, out_dir: Path) -> dict[str, Path]:
        """Write the ground truth: mesh (PLY), centreline (CSV) and world.json (spec, length)."""
        out_dir = Path(out_dir)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            paths = {
                "mesh": out_dir / "world.ply",
                "centreline": out_dir / "centreline.csv",
                "summary": out_dir / "world.json",
            }
            with atomic.replacing(paths["mesh"]) as tmp:
                self.mesh.export(tmp)
            with atomic.replacing(paths["centreline"]) as tmp:
                np.savetxt(tmp, self.centreline, delimiter=",", fmt="%.4f", header="x_m,y_m,z_m", comments="")
            summary = {
                "name": self.name,
                "spec": self.spec,
                "length_m": self.length,
                "closed": self.closed,
                **self.facts,
            }
            atomic.write_text(paths["summary"], json.dumps(summary, indent=2) + "\n")
        except OSError as err:
            raise WorldError(f"{out_dir}: cannot write the world export ({err.strerror})") from None
        return paths
