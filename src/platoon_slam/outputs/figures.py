"""Figures (matplotlib, no display) for the map outputs and the experiment reports: one style,
metres on every axis, each figure saved as PNG and SVG (dense point clouds rasterised inside
the SVG to keep it small)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..formats import atomic  # noqa: E402

COLOURS = {"lead": "#d6402a", "follower": "#2b73d6", "truth": "#222222"}
# A longer platoon's robots in order (lead, follower1, follower2, ...): the pair's colours first.
PLATOON_COLOURS = ["#d6402a", "#2b73d6", "#1f9e55", "#8e44ad", "#e08a1e", "#17a2b8", "#6c757d", "#a0522d"]
METHOD_COLOURS = {"odometry": "#999999", "platoon": "#e08a1e", "platoon-icp": "#2b73d6", "graph": "#1f9e55"}
MAX_POINTS = 60_000  # drawn per panel: enough to show walls, fast to draw


def style() -> None:
    plt.rcParams.update(
        {
            "figure.dpi": 110,
            "savefig.dpi": 150,
            "font.size": 9,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "legend.frameon": False,
            "svg.fonttype": "none",
            "svg.hashsalt": "platoon-slam",
        }
    )


def save(fig, path: Path) -> Path:
    """``path``.png and ``path``.svg; returns the PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for suffix in (".png", ".svg"):
        with atomic.replacing(path.with_suffix(suffix)) as tmp:
            # No date in the SVG (and svg.hashsalt in style): the same figure, the same bytes.
            fig.savefig(tmp, bbox_inches="tight", metadata={"Date": None} if suffix == ".svg" else None)
    plt.close(fig)
    return path.with_suffix(".png")


def thin(points: np.ndarray, n: int = MAX_POINTS, seed: int = 0) -> np.ndarray:
    if len(points) <= n:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n, replace=False)]


def top_view(
    ax,
    cloud: np.ndarray,
    trajectories: dict[str, np.ndarray],
    title: str,
    truth: Optional[np.ndarray] = None,
    cmap: str = "Greys_r",
    size: float = 0.3,
):
    """The map from above, shaded by height, with trajectories, start (blue star) and end
    (red star) as in the paper's Fig. 7, and a scale bar; returns the points' artist (for a
    colour bar), None without points."""
    pts = thin(cloud)
    shade = None
    if len(pts):
        order = np.argsort(-pts[:, 2])  # high points first: floor and walls stay visible
        flat = np.ptp(pts[:, 2]) < 1e-6  # a 2D map: one colour, not a height scale
        shade = ax.scatter(
            pts[order, 0],
            pts[order, 1],
            c="#555555" if flat else pts[order, 2],
            s=size,
            cmap=None if flat else cmap,
            rasterized=True,
            linewidths=0,
        )
        shade = None if flat else shade
    if truth is not None:
        ax.plot(truth[:, 0], truth[:, 1], color=COLOURS["truth"], lw=0.8, ls="--", label="true lead path")
    named = list(trajectories.items())
    for k, (name, xyz) in reversed(list(enumerate(named))):  # the first (the lead) on top
        colour = COLOURS.get(name, PLATOON_COLOURS[k % len(PLATOON_COLOURS)] if len(named) > 2 else "#1f9e55")
        ax.plot(xyz[:, 0], xyz[:, 1], color=colour, lw=1.2, label=name)
    first = next(iter(trajectories.values()), None)  # the lead's, or the one robot's
    if first is not None and len(first):
        ax.plot(*first[0, :2], marker="*", ms=12, color="#2b73d6", mec="k", ls="", label="start")
        ax.plot(*first[-1, :2], marker="*", ms=12, color="#d6402a", mec="k", ls="", label="end")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    scale_bar(ax)
    return shade


def scale_bar(ax) -> None:
    """A bar of a round length (1, 2 or 5 times a power of ten metres), about a fifth of the
    view's width, in the lower right corner."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    ax.autoscale_view()
    width = abs(np.diff(ax.get_xlim())[0])
    target = width / 5 if width > 0 else 1.0
    power = 10.0 ** np.floor(np.log10(target))
    length = max(m * power for m in (1, 2, 5) if m * power <= target)
    label = f"{length:g} m" if length >= 1 else f"{100 * length:g} cm"
    ax.add_artist(
        AnchoredSizeBar(
            ax.transData,
            length,
            label,
            "lower right",
            pad=0.4,
            sep=3,
            frameon=True,
            size_vertical=width / 300,
            color="black",
        )
    )


def map_top(path: Path, cloud: np.ndarray, trajectories: dict[str, np.ndarray], title: str) -> Path:
    """A map folder's map_top.png (and .svg): the map from above coloured by height with its
    colour bar, axes in metres, a scale bar, every robot's path and a legend."""
    style()
    pts = cloud if len(cloud) else np.zeros((1, 3))
    span = np.ptp(np.vstack([pts[:, :2]] + [t[:, :2] for t in trajectories.values() if len(t)]), axis=0) + 1.0
    width = 9.0
    height = float(np.clip(width * span[1] / span[0], 3.5, 11.0))
    fig, ax = plt.subplots(figsize=(width, height))
    shade = top_view(ax, cloud, trajectories, title, cmap="viridis", size=1.0)
    if shade is not None:
        fig.colorbar(shade, ax=ax, label="height (m)", shrink=0.8, pad=0.02)
    ax.legend(loc="upper left", fontsize=8, frameon=True, framealpha=0.8)
    return save(fig, path)


def isometric(ax, cloud: np.ndarray, title: str, elev: float = 55.0, azim: float = -60.0) -> None:
    """A 3D view from above at an angle, coloured by height (the paper's Fig. 10)."""
    pts = thin(cloud, 120_000)
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=pts[:, 2], s=0.2, cmap="viridis", rasterized=True, linewidths=0)
    if len(pts):
        ax.set_box_aspect(np.maximum(np.ptp(pts, axis=0), 1e-3))  # true proportions: metres alike on all axes
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title)


def cross_section_figure(profile: np.ndarray, path: Path) -> Path:
    """Width and height of the tube along its length (rows: distance, width, height)."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 4.5), sharex=True)
    for ax, column, label in ((axes[0], 1, "width (m)"), (axes[1], 2, "height (m)")):
        ax.plot(profile[:, 0], profile[:, column], color="#2b73d6", lw=1.2)
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0)
    axes[1].set_xlabel("distance along the lead's path (m)")
    axes[0].set_title("cross-section profile of the tube (from the map)")
    return save(fig, path)


def scan_maps(path: Path, title: str, scans: list, trajectories: dict[str, np.ndarray], voxel: float = 0.05) -> Path:
    """One panel per trajectory: the 2D scans (robot frame) placed by its (N,3,3) poses, so
    maps made from different poses stand side by side (the single-robot benchmarks)."""
    from ..geometry import se2
    from ..mapping.point_map import voxel_downsample

    style()
    fig, axes = plt.subplots(1, len(trajectories), figsize=(6 * len(trajectories), 6), squeeze=False)
    for ax, (label, poses) in zip(axes[0], trajectories.items()):
        cloud = voxel_downsample(
            np.vstack([np.column_stack([se2.transform_points(T, s), np.zeros(len(s))]) for T, s in zip(poses, scans)]),
            voxel,
        )
        top_view(ax, cloud, {"robot": np.column_stack([poses[:, :2, 2], np.zeros(len(poses))])}, f"{title}: {label}")
    return save(fig, path)
