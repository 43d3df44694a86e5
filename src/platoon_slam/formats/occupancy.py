"""Occupancy maps in the formats robots use: a ROS map_server grid (PGM + YAML, as
`map_server`/`nav2_map_server` load it) and an OctoMap binary tree (`.bt`, as octovis,
octomap_server and RViz's octomap plugin open it).

The `.bt` layout (OctoMap's OcTreeBase::writeBinaryNode): a text header, then the tree depth
first from the root, two bytes an inner node holding two bits per child (children 0-3, then
4-7; 00 unknown, 01 free leaf, 10 occupied leaf, 11 inner node), the child index being the
key's bit at that depth, x + 2 y + 4 z. Keys are floor(coordinate / resolution) + 2^15, 16
levels. Eight equal leaves are pruned into their parent, as OctoMap does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import PlatoonSlamError
from . import atomic

DEPTH = 16
FREE, OCCUPIED, INNER = 1, 2, 3
PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN = 254, 0, 205  # map_server's trinary reading of the image


def write_map_server(stem: Path | str, plan: np.ndarray, origin: np.ndarray, resolution: float) -> tuple[Path, Path]:
    """``stem``.pgm and ``stem``.yaml from a grid (100 occupied, 0 free, -1 unknown; row 0 at the
    lowest y) whose lower-left corner is ``origin`` (x, y)."""
    stem = Path(stem)
    image = np.full(plan.shape, PGM_UNKNOWN, np.uint8)
    image[plan == 0], image[plan == 100] = PGM_FREE, PGM_OCCUPIED
    pgm, yaml_path = stem.with_suffix(".pgm"), stem.with_suffix(".yaml")
    height, width = plan.shape
    try:
        atomic.write_bytes(
            pgm, f"P5\n# platoon-slam floor plan\n{width} {height}\n255\n".encode() + image[::-1].tobytes()
        )
        atomic.write_text(
            yaml_path,
            f"image: {pgm.name}\nresolution: {resolution:.6f}\n"
            f"origin: [{origin[0]:.6f}, {origin[1]:.6f}, 0.0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n",
        )
    except OSError as err:
        raise PlatoonSlamError(f"{stem}: cannot write the occupancy grid ({err.strerror})") from None
    return pgm, yaml_path


def octomap_keys(points: np.ndarray, resolution: float) -> np.ndarray:
    keys = np.floor(points / resolution).astype(np.int64) + (1 << (DEPTH - 1))
    if len(keys) and (keys.min() < 0 or keys.max() >= 1 << DEPTH):
        raise PlatoonSlamError(
            f"the map reaches beyond OctoMap's {resolution * (1 << (DEPTH - 1)):.0f} m from the origin"
        )
    return keys


def _pack(keys: np.ndarray, bits: int) -> np.ndarray:
    return (keys[:, 0] << (2 * bits)) | (keys[:, 1] << bits) | keys[:, 2]


def _morton(keys: np.ndarray, level: int) -> np.ndarray:
    """The path from the root to nodes at ``level`` as base-8 digits x + 2y + 4z, padded to
    the leaves: sorting by it (then by level) is the tree's depth-first order."""
    code = np.zeros(len(keys), np.int64)
    for bit in range(level - 1, -1, -1):
        code = code * 8 + ((keys[:, 0] >> bit) & 1) + 2 * ((keys[:, 1] >> bit) & 1) + 4 * ((keys[:, 2] >> bit) & 1)
    return code << (3 * (DEPTH - level))


def octree_nodes(occupied: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, int]:
    """The inner nodes' 16-bit child words in depth-first order, and the number of nodes."""
    keys = np.vstack([occupied, free]).astype(np.int64)
    state = np.concatenate([np.full(len(occupied), OCCUPIED), np.full(len(free), FREE)])
    # A voxel both occupied and free (two points of view) is occupied, as OctoMap's hits win.
    _, first = np.unique(_pack(keys, DEPTH), return_index=True)
    keys, state = keys[first], state[first]
    inner_words, inner_codes, inner_levels, nodes = [], [], [], 1
    for level in range(DEPTH, 0, -1):  # the nodes at ``level``, grouped under their parents
        parents, child = keys >> 1, (keys[:, 0] & 1) + 2 * (keys[:, 1] & 1) + 4 * (keys[:, 2] & 1)
        packed, index = np.unique(_pack(parents, level - 1), return_inverse=True)
        word = np.zeros(len(packed), np.int64)
        np.add.at(word, index, state << (2 * child))
        count = np.bincount(index, minlength=len(packed))
        parent_keys = np.zeros((len(packed), 3), np.int64)
        parent_keys[index] = parents
        pruned = np.zeros(len(packed), np.int64)  # eight equal leaves become one
        for leaf in (FREE, OCCUPIED):
            same = (count == 8) & (word == sum(leaf << (2 * c) for c in range(8)))
            pruned[same] = leaf
        inner = pruned == 0
        nodes += int(count[inner].sum())
        inner_words.append(word[inner])
        inner_codes.append(_morton(parent_keys[inner], level - 1))
        inner_levels.append(np.full(int(inner.sum()), level - 1))
        keys, state = parent_keys, np.where(inner, INNER, pruned)
    if not inner_words[-1].size:  # everything pruned into the root: spell out its eight children
        inner_words[-1] = np.array([sum(int(state[0]) << (2 * c) for c in range(8))])
        inner_codes[-1], inner_levels[-1], nodes = np.zeros(1, np.int64), np.zeros(1, np.int64), 9
    words, codes, levels = map(np.concatenate, (inner_words, inner_codes, inner_levels))
    order = np.lexsort((levels, codes))
    return words[order], nodes


def write_octomap(path: Path | str, occupied: np.ndarray, free: np.ndarray, resolution: float) -> Path:
    """An OctoMap `.bt` of the voxels at ``occupied`` and ``free`` (their centres, (N, 3), m)."""
    path = Path(path)
    if not len(occupied) and not len(free):
        raise PlatoonSlamError(f"{path}: an octree needs at least one known voxel")
    words, nodes = octree_nodes(octomap_keys(occupied, resolution), octomap_keys(free, resolution))
    header = (
        f"# Octomap OcTree binary file\n# written by platoon-slam\nid OcTree\nsize {nodes}\nres {resolution:g}\ndata\n"
    )
    data = np.empty(2 * len(words), np.uint8)
    data[0::2], data[1::2] = words & 0xFF, words >> 8
    try:
        atomic.write_bytes(path, header.encode() + data.tobytes())
    except OSError as err:
        raise PlatoonSlamError(f"{path}: cannot write the octree ({err.strerror})") from None
    return path
