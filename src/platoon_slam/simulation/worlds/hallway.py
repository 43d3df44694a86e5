"""The paper's rectangular hallway loop (Sec. 4.1): 21.96 m x 17.86 m along the corridor
centreline (79.64 m), corridors 2 m wide and 3 m high, built from boxes.

Free space is the ring between an outer and an inner rectangle. Solid boxes bound it: a floor
slab, a ceiling slab, outer wall segments broken by door recesses (a door leaf set back behind
each gap), and the inner block with pillars standing out of its faces. Boxes overlap so no ray
from the corridor can leave.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from ...config import HallwayWorld
from ...geometry.polyline import resample_polyline
from .base import World

WALL = 0.25  # wall thickness
DOOR_WIDTH = 0.9
DOOR_RECESS = 0.15
PILLAR = (0.35, 0.15)  # along the wall, out of the wall


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _wall_with_doors(a, b, outward, rng, cfg, height) -> list[trimesh.Trimesh]:
    """Outer wall from a to b (2D points on the corridor edge), with door recesses."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = np.linalg.norm(b - a)
    along = (b - a) / length
    n_doors = int(length // cfg.door_spacing)
    spaced: Any = (np.arange(n_doors) + 0.5) * length / max(n_doors, 1) if n_doors else []
    centres = [c + rng.uniform(-0.5, 0.5) for c in spaced]
    cuts = [0.0] + [x for c in centres for x in (c - DOOR_WIDTH / 2, c + DOOR_WIDTH / 2)] + [length]
    boxes = []

    def slab(p0, p1, depth0, depth1):
        corners = np.array([p0 + depth0 * outward, p1 + depth1 * outward, p0 + depth1 * outward, p1 + depth0 * outward])
        return _box([*corners.min(axis=0), 0.0], [*corners.max(axis=0), height])

    # Solid wall pieces between doors (extend past the ends to close the corners).
    for i in range(0, len(cuts), 2):
        s0, s1 = cuts[i], cuts[i + 1]
        s0 = s0 - WALL if i == 0 else s0
        s1 = s1 + WALL if i + 2 >= len(cuts) else s1
        boxes.append(slab(a + s0 * along, a + s1 * along, 0.0, WALL))
    for c in centres:  # door leaves behind the recesses
        boxes.append(
            slab(a + (c - DOOR_WIDTH / 2) * along, a + (c + DOOR_WIDTH / 2) * along, DOOR_RECESS, DOOR_RECESS + 0.05)
        )
    return boxes


def generate(cfg: HallwayWorld, seed: int) -> World:
    rng = np.random.default_rng([seed, 0x4A11])
    X, Y, W, H = cfg.size_x, cfg.size_y, cfg.width, cfg.height
    h = W / 2
    solids = [
        _box([-h - 1, -h - 1, -0.2], [X + h + 1, Y + h + 1, 0.0]),  # floor
        _box([-h - 1, -h - 1, H], [X + h + 1, Y + h + 1, H + 0.2]),  # ceiling
        _box([h, h, 0.0], [X - h, Y - h, H]),  # inner block
    ]
    edges = [  # outer corridor edges, with their outward normals
        ((-h, -h), (X + h, -h), np.array([0.0, -1.0])),
        ((X + h, -h), (X + h, Y + h), np.array([1.0, 0.0])),
        ((X + h, Y + h), (-h, Y + h), np.array([0.0, 1.0])),
        ((-h, Y + h), (-h, -h), np.array([-1.0, 0.0])),
    ]
    for a, b, out in edges:
        solids += _wall_with_doors(a, b, out, rng, cfg, H)
    solids += _pillars(cfg, rng)
    mesh: Any = trimesh.util.concatenate(solids)  # a Trimesh
    # Centreline: start mid-way along the first side, counter-clockwise back to the start.
    corners = np.array([[X / 2, 0], [X, 0], [X, Y], [0, Y], [0, 0]], float)
    centreline = resample_polyline(corners, 0.05, closed=True)
    centreline = np.column_stack([centreline, np.zeros(len(centreline))])
    spec = {"type": "hallway", "seed": seed, **cfg.model_dump(mode="json", exclude={"seed", "type"})}
    facts = {"loop_m": [X, Y], "width_m": W, "height_m": H}
    return World("hallway", mesh, centreline, True, "concrete", spec, [], facts)


def _pillars(cfg: HallwayWorld, rng) -> list[trimesh.Trimesh]:
    """Pillars standing out of the inner block's faces into the corridor."""
    X, Y, W, H = cfg.size_x, cfg.size_y, cfg.width, cfg.height
    h = W / 2
    along, out = PILLAR
    boxes = []
    sides = [  # (start, end, inward-to-corridor normal) of the inner block faces
        (np.array([h, h]), np.array([X - h, h]), np.array([0.0, -1.0])),
        (np.array([X - h, h]), np.array([X - h, Y - h]), np.array([1.0, 0.0])),
        (np.array([X - h, Y - h]), np.array([h, Y - h]), np.array([0.0, 1.0])),
        (np.array([h, Y - h]), np.array([h, h]), np.array([-1.0, 0.0])),
    ]
    for a, b, normal in sides:
        length = np.linalg.norm(b - a)
        direction = (b - a) / length
        for c in np.arange(cfg.pillar_spacing / 2, length, cfg.pillar_spacing) + rng.uniform(-0.3, 0.3):
            if not 0.5 < c < length - 0.5:
                continue
            p0 = a + (c - along / 2) * direction - 0.05 * normal
            p1 = a + (c + along / 2) * direction + out * normal
            lo, hi = np.minimum(p0, p1), np.maximum(p0, p1)
            boxes.append(_box([*lo, 0.0], [*hi, H]))
    return boxes
