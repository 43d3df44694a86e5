"""A self-contained HTML page to look around a map: the point cloud (and mesh, where there is
one), every robot's trajectory, the scan positions and the loop closures, with orbit, pan,
zoom, colour by height or by scan (a 2D map's default), a colour legend, a scale bar, a roof
cut, and a tool that measures between two picked points. Any map folder: the platoon's, a
single robot's 2D map, the stop-and-go mode's.

The page needs no network and no libraries: its WebGL2 code (viewer.js, ours) and its data
(base64 float32 arrays) are inside it. Maps larger than the point budget are decimated
(uniformly at random, seeded) so that a 1 km tube stays responsive.
"""

from __future__ import annotations

import base64
import json
import logging
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any, Optional

import numpy as np
from scipy.spatial import cKDTree

from ..errors import PlatoonSlamError
from ..formats import atomic, manifest
from ..outputs.map_folder import read as read_map_folder

log = logging.getLogger(__name__)
POINT_BUDGET = 1_500_000  # WebGL draws this many points smoothly on a laptop's integrated GPU
COLOURS = {"lead": [0.90, 0.24, 0.16, 1.0], "follower": [0.16, 0.47, 0.90, 1.0], "robot": [0.15, 0.75, 0.35, 1.0]}
# A longer platoon's robots in order (lead, follower1, follower2, ...), the pair's colours first.
PLATOON_COLOURS = [
    [0.90, 0.24, 0.16, 1.0],
    [0.16, 0.47, 0.90, 1.0],
    [0.15, 0.75, 0.35, 1.0],
    [0.56, 0.27, 0.68, 1.0],
    [0.88, 0.54, 0.12, 1.0],
    [0.09, 0.64, 0.72, 1.0],
    [0.55, 0.55, 0.55, 1.0],
    [0.63, 0.32, 0.18, 1.0],
]
ROOF_CUT_M = 1.2  # above the robots' base: the robots (0.18 m) and the laser (0.28 m) well below it


def _b64(array: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def page_data(
    map_dir: Path, point_budget: int = POINT_BUDGET, mesh: Optional[tuple[np.ndarray, np.ndarray]] = None, seed: int = 0
) -> dict:
    """What the page shows, from any map folder (outputs/map_folder.py: the map, every trajectory,
    the loop closures) and an optional mesh (vertices, triangles)."""
    folder = read_map_folder(map_dir)
    cloud = folder.cloud
    paths = {name: poses[:, :3, 3] for name, (_, poses) in folder.trajectories.items()}
    lead = paths[folder.scanner]  # the poses the scans were taken at
    total = len(cloud)
    # In random order (seeded), so that any first n points are a uniform sample: the page
    # draws only the first LOD_POINTS while the view moves, all of them when it rests.
    order = np.random.default_rng(seed).permutation(total)[:point_budget]
    cloud = cloud[order]
    if total > point_budget:
        log.info("map decimated to %d of %d points for the viewer", point_budget, total)
    everything = [cloud, *paths.values()]
    if mesh is not None:
        everything.append(mesh[0])
    stacked = np.vstack([a for a in everything if len(a)]) if any(len(a) for a in everything) else np.zeros((1, 3))
    origin = np.round(stacked.mean(axis=0), 1)
    lo, hi = stacked.min(axis=0) - origin, stacked.max(axis=0) - origin
    # Each point's scan: the scan position nearest to it (map points are merged across scans in
    # voxels, so this is where it was most likely seen from, not a stored label).
    scan = cKDTree(lead).query(cloud, workers=-1)[1] if len(lead) and len(cloud) else np.zeros(len(cloud), int)
    above = _above_path(cloud, lead)
    data: dict[str, Any] = {
        "origin": origin.tolist(),
        "extent": [*lo.tolist(), *hi.tolist()],
        "points": _b64(cloud - origin, "<f4"),
        "scan": _b64(np.minimum(scan, 65535), "<u2"),
        "above": _b64(above, "<f4"),
        "roof_cut": _roof_cut(above),
        "flat": folder.flat,
        "scans": int(len(lead)),
        "mode": folder.mode,
        "total_points": int(total),
        "decimated": bool(total > point_budget),
        "lines": [],
        "markers": [],
        "mesh": None,
    }
    data["lines"], data["markers"] = _layers(paths, lead, folder.closures, origin)
    if mesh is not None:
        vertices, faces = mesh
        data["mesh"] = {
            "xyz": _b64(vertices - origin, "<f4"),
            "normals": _b64(_vertex_normals(vertices, faces), "<f4"),
            "index": _b64(faces.ravel(), "<u4"),
            "above": _b64(_above_path(vertices, lead), "<f4"),
        }
    return data


def _layers(paths: dict, lead: np.ndarray, closures: list, origin: np.ndarray) -> tuple[list, list]:
    """The page's lines (each trajectory, the accepted and rejected loop closures) and markers
    (the scan positions, the start and the end)."""
    lines: list[dict] = []
    markers: list[dict] = []
    for k, (name, path) in enumerate(paths.items()):
        fallback = PLATOON_COLOURS[k % len(PLATOON_COLOURS)] if len(paths) > 2 else COLOURS["robot"]
        if len(path) > 1:
            lines.append(
                {
                    "group": "trajectories",
                    "name": name,
                    "rgba": COLOURS.get(name, fallback),
                    "xyz": _b64(path - origin, "<f4"),
                }
            )
    if len(lead):
        markers += [
            {
                "group": "scans",
                "name": "scan positions",
                "rgba": [1.0, 0.85, 0.3, 1.0],
                "size": 4.0,
                "xyz": _b64(lead - origin, "<f4"),
            },
            {
                "group": "scans",
                "name": "start",
                "rgba": [0.2, 0.8, 0.2, 1.0],
                "size": 11.0,
                "xyz": _b64(lead[:1] - origin, "<f4"),
            },
            {
                "group": "scans",
                "name": "end",
                "rgba": [1.0, 0.27, 1.0, 1.0],
                "size": 11.0,
                "xyz": _b64(lead[-1:] - origin, "<f4"),
            },
        ]
        for accepted, rgba in ((True, [0.2, 0.93, 0.5, 1.0]), (False, [0.55, 0.55, 0.55, 1.0])):
            pairs = [(a, b) for a, b, ok in closures if ok == accepted and max(a, b) < len(lead)]
            if pairs:
                xyz = lead[np.array(pairs).ravel()] - origin
                lines.append(
                    {
                        "group": "closures",
                        "name": "accepted" if accepted else "rejected",
                        "rgba": rgba,
                        "pairs": True,
                        "xyz": _b64(xyz, "<f4"),
                    }
                )
    return lines, markers


def _above_path(xyz: np.ndarray, path: Optional[np.ndarray]) -> np.ndarray:
    """Each point's height above the nearest pose of ``path`` (the robots' base, on the floor):
    the roof cut hides what is high above the robots, on a sloping tube as on a flat one."""
    if path is None or not len(path) or not len(xyz):
        return np.zeros(len(xyz))
    return xyz[:, 2] - path[cKDTree(path[:, :2]).query(xyz[:, :2], workers=-1)[1], 2]


def _roof_cut(above: np.ndarray) -> dict:
    """The roof cut's range and where it starts: where the map has a roof over the robots (a
    tenth of its points more than 1.5 m above their path), it starts hiding what is more than
    ROOF_CUT_M above them, so that the default view looks onto the floor and the paths, not
    onto the ceiling; else it starts hiding nothing."""
    top = float(above.max()) if len(above) else 0.0
    roofed = len(above) and np.mean(above > 1.5) > 0.1
    return {"max": top, "default": min(ROOF_CUT_M, top) if roofed else None}


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    normals = np.zeros_like(vertices, dtype=float)
    face_normals = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    for k in range(3):
        np.add.at(normals, faces[:, k], face_normals)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)


def render_page(data: dict, title: str) -> str:
    package = resources.files(__package__)
    page = Template(package.joinpath("page.html").read_text(encoding="utf-8"))
    script = package.joinpath("viewer.js").read_text(encoding="utf-8")
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")  # never ends its <script>
    return page.substitute(title=_html_escape(title), data=payload, script=script)


def _html_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def write_viewer(
    map_dir: Path | str,
    out: Optional[Path | str] = None,
    point_budget: int = POINT_BUDGET,
    mesh: Optional[tuple[np.ndarray, np.ndarray]] = None,
    title: Optional[str] = None,
) -> Path:
    """Write the viewer page for a `platoon-slam map` output folder (default: its view.html)."""
    map_dir = Path(map_dir)
    out = Path(out) if out is not None else map_dir / "view.html"
    if mesh is None and (map_dir / "mesh.ply").is_file():  # `platoon-slam mesh` wrote one
        import trimesh

        loaded: Any = trimesh.load(map_dir / "mesh.ply", process=False)  # a Trimesh (typed as any geometry)
        mesh = (np.asarray(loaded.vertices), np.asarray(loaded.faces))
    html = render_page(page_data(map_dir, point_budget, mesh), title or f"platoon-slam map: {map_dir.resolve().name}")
    try:
        atomic.write_text(out, html)
    except OSError as err:
        raise PlatoonSlamError(f"{out}: cannot write the viewer page ({err.strerror})") from None
    manifest.add(map_dir, {"view": out}, "view")  # a page written elsewhere is not the folder's
    return out
