"""A top view of a map: points shaded by height, trajectories drawn over them."""

from __future__ import annotations

import numpy as np

COLOURS = {"lead": (230, 60, 40), "follower": (40, 120, 230)}


def top_view(cloud: np.ndarray, trajectories: dict[str, np.ndarray], max_pixels: int = 1600,
             resolution: float = 0.03) -> np.ndarray:
    """(H, W, 3) uint8 image, north up (+y), one pixel per ``resolution`` metres at most."""
    xy = cloud[:, :2] if len(cloud) else np.zeros((1, 2))
    every = [xy] + [t[:, :2] for t in trajectories.values() if len(t)]
    lo = np.min([a.min(axis=0) for a in every], axis=0) - 0.5
    hi = np.max([a.max(axis=0) for a in every], axis=0) + 0.5
    res = max(resolution, float((hi - lo).max()) / max_pixels)
    w, h = (np.ceil((hi - lo) / res).astype(int) + 1)
    img = np.full((h, w, 3), 255, np.uint8)
    if len(cloud):
        z = cloud[:, 2]
        shade = 1.0 - np.clip((z - np.percentile(z, 2)) / max(np.ptp(z), 1e-6), 0, 1)
        order = np.argsort(-z)  # draw high points first so the floor and walls win
        px = ((xy[order] - lo) / res).astype(int)
        grey = (40 + 170 * shade[order]).astype(np.uint8)
        img[h - 1 - px[:, 1], px[:, 0]] = grey[:, None]
    for name, traj in trajectories.items():
        colour = COLOURS.get(name, (20, 160, 60))
        for a, b in zip(traj[:-1, :2], traj[1:, :2]):
            steps = max(2, int(np.linalg.norm(b - a) / res) + 1)
            line = ((a + (b - a) * np.linspace(0, 1, steps)[:, None] - lo) / res).astype(int)
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    img[np.clip(h - 1 - line[:, 1] + dy, 0, h - 1), np.clip(line[:, 0] + dx, 0, w - 1)] = colour
    return img
