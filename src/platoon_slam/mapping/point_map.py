"""The global point map (paper Sec. 3.4): lead scans placed by their poses, voxel-merged."""

from __future__ import annotations

import numpy as np


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel (a square cell for 2D points): the mean of the points inside it."""
    if len(points) == 0:
        return points.reshape(0, points.shape[1] if points.ndim == 2 else 3)
    cells = np.floor(points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    # One integer per voxel (row-major index): a 1D unique is far faster than unique rows.
    keys = cells[:, 0]
    for axis in range(1, cells.shape[1]):
        keys = keys * span[axis] + cells[:, axis]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.column_stack(
        [np.bincount(inverse, weights=points[:, i], minlength=len(counts)) for i in range(points.shape[1])]
    )
    return sums / counts[:, None]


class PointMap:
    """Accumulates scans, downsampling each as it arrives so memory stays bounded per scan."""

    def __init__(self, voxel: float):
        self.voxel = voxel
        self._parts: list[np.ndarray] = []

    def add(self, points_world: np.ndarray) -> None:
        self._parts.append(voxel_downsample(points_world, self.voxel))

    @property
    def parts(self) -> list[np.ndarray]:
        """Each scan as added (voxelled): what a checkpoint keeps."""
        return self._parts

    def restore(self, parts: list[np.ndarray]) -> None:
        self._parts = list(parts)

    def points(self) -> np.ndarray:
        if not self._parts:
            return np.zeros((0, 3))
        return voxel_downsample(np.vstack(self._parts), self.voxel)
