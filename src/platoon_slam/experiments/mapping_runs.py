"""One recording mapped by several methods, each evaluated against the ground truth: the
common step of the hallway and lava-tube experiments."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

KEPT = ("lead", "follower", "map", "map_fitted", "mesh", "rectangle", "tube_length", "world")


def map_methods(
    recording: Path,
    folder: Path,
    methods: dict[str, dict],
    mapping: dict,
    mesh: Optional[str] = None,
    view: Optional[str] = None,
) -> dict:
    """For each method (name -> its overrides of ``mapping``): its outputs in ``folder/name``
    and its evaluation; the ``mesh`` method's map also meshed, the ``view`` method's viewer
    page written."""
    from ..config import MappingConfig, merge
    from ..evaluation.report import evaluate
    from ..outputs.platoon import summary, write_mesh_outputs, write_outputs
    from ..mapper import map_recording
    from ..viewer import write_viewer

    from . import stage

    out = {}
    for name, overrides in methods.items():
        stage(f"{folder.name}: mapping with {name}")
        result = map_recording(recording, MappingConfig.model_validate(merge(mapping, overrides)))
        write_outputs(result, folder / name, overwrite=True, source=str(recording))
        if name == mesh:
            stage(f"{folder.name}: meshing the {name} map")
            write_mesh_outputs(folder / name)
        stage(f"{folder.name}: evaluating the {name} map")
        report = evaluate(recording, folder / name)
        s = summary(result)
        out[name] = {
            "scans": s["cycles"],
            "map_seconds": s["seconds_total"],
            "loop_closures": s["loop_closures"],
            **{key: report[key] for key in KEPT if key in report},
        }
    if view is not None:
        stage(f"{folder.name}: writing the viewer page")
        write_viewer(folder / view)
    return out


def true_path(recording: Path, map_dir: Path, robot: str = "lead"):
    """The robot's true path at its mapped stamps, in the map's frame (the map anchored at the
    true start), for drawing beside the estimate."""
    import numpy as np

    from ..datasets import Recording
    from ..evaluation import metrics
    from ..evaluation.report import associate, ground_truth_poses
    from ..formats import tum

    stamps, est = tum.read(Path(map_dir) / f"{robot}.tum")
    with Recording(recording) as rec:
        gt = associate(stamps, *ground_truth_poses(rec, robot))
    return (np.linalg.inv(metrics.start_anchor(est, gt)) @ gt)[:, :3, 3]


def top_views(seed_dir: Path, titles: dict[str, str], path: Path, truth=None, legend: str = "best") -> Path:
    """One top view per method (name -> panel title) of the maps in ``seed_dir/name``, side by
    side, with both robots' paths (and the true lead path, if given); the figure's PNG."""
    import matplotlib.pyplot as plt

    from ..formats import pointcloud, tum
    from ..outputs import figures

    fig, axes = plt.subplots(1, len(titles), figsize=(5.5 * len(titles), 5), squeeze=False)
    for ax, (name, title) in zip(axes[0], titles.items()):
        trajectories = {
            robot: tum.read(seed_dir / name / f"{robot}.tum")[1][:, :3, 3] for robot in ("lead", "follower")
        }
        figures.top_view(ax, pointcloud.read_ply(seed_dir / name / "map.ply"), trajectories, title, truth)
    axes[0][0].legend(loc=legend, fontsize=7)
    return figures.save(fig, path)
