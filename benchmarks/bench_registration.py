"""Where the 3D registration's heading precision goes (issue 20): consecutive lead sweeps of the
200 m tube registered from their true relative pose, as the mapper prepares them, with one part
of the simulation or of the pipeline made ideal at a time; each step's heading error against
the simulator's truth.

    python benchmarks/bench_registration.py [--seeds 3] [--workers 2] [--length 200]

Sensor variants simulate the run again with that error switched off (same world, other noise
draws); pipeline variants register the default run's sweeps differently (same draws: compare
them pairwise). "first point per voxel" is the source pick before the fix (icp3d._subsample),
"point-to-plane" the objective before the symmetric one; "exact normals" takes every point's
normal from the world mesh; "local map" registers each sweep to the previous three merged at
their true poses (an ideal local map), "t-2 to t+2" to the two on each side so merged, "the mesh
every 2 cm" to the world mesh densely sampled (a perfect map).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from results import REPO, RESULTS, Results

from bench_methods import mean_std, rows_of, seeded_parser

SENSORS = {
    "as simulated": {},
    "exact ranges": {"laser": {"noise": "none", "range_resolution": 0.0}},
    "no mixed pixels or dropouts": {
        "laser": {"mixed_pixel_probability": 0.0, "edge_dropout_probability": 0.0, "dropout_probability": 0.0}
    },
    "exact servo": {"servo": {"backlash_deg": 0.0, "resolution_deg": 0.001}},
}
SENSORS["all three ideal"] = {
    "laser": {**SENSORS["exact ranges"]["laser"], **SENSORS["no mixed pixels or dropouts"]["laser"]},
    "servo": SENSORS["exact servo"]["servo"],
}


@dataclass(frozen=True)
class Pipeline:
    overrides: dict = field(default_factory=dict)  # registration settings
    local: int = 0  # register to the previous this many sweeps merged at their true poses
    around: int = 0  # ... to the sweeps this many on each side (t excluded) at their true poses
    first: bool = False  # the source pick before the fix: the first point per voxel
    exact: bool = False  # every point's normal from the world mesh
    dense: bool = False  # the target: the world mesh sampled every 2 cm, exact normals


PIPELINES = {
    "default": Pipeline(),
    "point-to-plane (before)": Pipeline({"objective": "point-to-plane"}),
    "0.10 m source voxels": Pipeline({"voxel": 0.10}),
    "0.10 m, first point per voxel (before)": Pipeline({"voxel": 0.10}, first=True),
    "exact normals": Pipeline(exact=True),
    "local map of 3": Pipeline(local=3),
    "local map of 3, 0.30 m normals": Pipeline({"normal_radius": 0.30}, local=3),
    "the sweeps t-2 to t+2 (t left out)": Pipeline(around=2),
    "the mesh every 2 cm (a dense ideal target)": Pipeline(dense=True),
}
FIGURE = REPO / "docs" / "images" / "registration_heading.png"
STUDIES = RESULTS / "studies"  # an investigation, whose findings docs/method.md gives: not on the dashboard
ABOUT = """Each lead step's 3D registration from the true step: its heading error by variant, mean ± std over seeds."""


def _first_per_voxel(points: np.ndarray, voxel: float) -> np.ndarray:
    """The source pick before the fix: the first point of each voxel in array order."""
    if not len(points):
        return np.zeros(0, int)
    _, first = np.unique(np.floor(points / voxel).astype(np.int64), axis=0, return_index=True)
    return np.sort(first)


def _sweeps(bag: Path):
    from platoon_slam.evaluation.heading_budget import sweeps_at_true_poses

    return sweeps_at_true_poses(bag)


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _heading_errors(sweeps: list, pipeline: str, mesh=None) -> np.ndarray:
    """Each step's registered heading minus the true one (rad)."""
    import platoon_slam.registration.icp3d as icp3d
    from platoon_slam.config import MappingConfig
    from platoon_slam.geometry import se3

    how = PIPELINES[pipeline]
    cfg = MappingConfig().registration.model_copy(update=how.overrides)
    pick = icp3d._subsample
    if how.first:
        icp3d._subsample = _first_per_voxel
    try:
        clouds = [_prepared(T, points, cfg, mesh if how.exact else None) for T, points in sweeps]
        errors = []
        for t in range(1, len(sweeps)):
            T0, T1 = sweeps[t - 1][0], sweeps[t][0]
            reg = icp3d.register3d(clouds[t], _target(sweeps, clouds, t, how, cfg, mesh), se3.inverse(T0) @ T1, cfg)
            errors.append((_yaw(T0 @ reg.T) - _yaw(T1) + math.pi) % (2 * math.pi) - math.pi)
        return np.array(errors)
    finally:
        icp3d._subsample = pick


def _prepared(T: np.ndarray, points: np.ndarray, cfg, mesh=None):
    """A sweep prepared as the mapper does; with ``mesh``, its normals the nearest face's."""
    from platoon_slam.geometry import se3
    from platoon_slam.registration.icp3d import Cloud3D
    from scipy.spatial import cKDTree

    cloud = Cloud3D.prepare(points, cfg)
    if mesh is not None:
        _, face = cKDTree(mesh.triangles_center).query(se3.transform_points(T, cloud.target))
        cloud.normals = mesh.face_normals[face] @ T[:3, :3]
    return cloud


def _target(sweeps: list, clouds: list, t: int, how: Pipeline, cfg, mesh):
    """What sweep t registers to: the previous sweep, or several merged at their true poses
    (in the previous one's frame), or the world mesh sampled densely around it."""
    from platoon_slam.geometry import se3
    from platoon_slam.registration.icp3d import Cloud3D

    T0 = sweeps[t - 1][0]
    near = range(max(0, t - how.local), t) if how.local else range(max(0, t - how.around), t + how.around + 1)
    if how.dense:
        return _dense_mesh_target(mesh, T0)
    if not (how.local or how.around):
        return clouds[t - 1]
    merged = [
        se3.transform_points(se3.inverse(T0) @ sweeps[i][0], sweeps[i][1]) for i in near if i != t and i < len(sweeps)
    ]
    return Cloud3D.prepare(np.vstack(merged), cfg)


def _dense_mesh_target(mesh, T0: np.ndarray, radius: float = 7.0, spacing: float = 0.02):
    """The world mesh within ``radius`` of the pose, sampled every ``spacing`` (seeded), with
    its faces' normals, in the pose's frame: what a registration would have with a perfect map."""
    import trimesh
    from platoon_slam.geometry import se3
    from platoon_slam.registration.icp3d import Cloud3D
    from scipy.spatial import cKDTree

    near = np.flatnonzero(np.linalg.norm(mesh.triangles_center - T0[:3, 3], axis=1) < radius)
    part = mesh.submesh([near], append=True)
    points, face = trimesh.sample.sample_surface(part, int(part.area / spacing**2), seed=1)
    local = se3.transform_points(se3.inverse(T0), points)
    return Cloud3D(local, part.face_normals[face] @ T0[:3, :3], cKDTree(local), np.arange(len(local)))


def run(args) -> list[dict]:
    sensors, seed, length = args
    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate
    from platoon_slam.simulation.worlds import build_world

    spec = validate({"seed": seed, "world": {"type": "lava-tube", "length": length}, **SENSORS[sensors]})
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "run.mcap"
        simulate(spec, bag)
        sweeps = list(_sweeps(bag))
    pipelines = list(PIPELINES) if sensors == "as simulated" else ["default"]
    mesh = build_world(spec.world, spec.world_seed).mesh if sensors == "as simulated" else None
    rows = []
    for pipeline in pipelines:
        e = np.degrees(_heading_errors(sweeps, pipeline, mesh))
        variant = pipeline if sensors == "as simulated" else sensors
        rows.append(
            {
                "variant": variant,
                "kind": "pipeline" if sensors == "as simulated" else "sensors",
                "seed": seed,
                "steps": len(e),
                "sigma_deg": float(np.std(e)),
                "mean_deg": float(np.mean(e)),
                "sum_deg": float(np.sum(e)),
                "cumulative_deg": np.cumsum(e).round(4).tolist(),
            }
        )
    return rows


def _figure(rows: list[dict]) -> None:
    """The heading error summed along the tube, per seed: the source pick before and after the
    fix, and the default."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = ["0.10 m, first point per voxel (before)", "0.10 m source voxels", "default"]
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
    for variant, colour in zip(shown, ["tab:red", "tab:orange", "tab:blue"]):
        for k, r in enumerate(r for r in rows if r["variant"] == variant):
            ax.plot(r["cumulative_deg"], color=colour, lw=1, label=variant if k == 0 else None)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xlabel("lead step")
    ax.set_ylabel("summed heading error (°)")
    ax.set_title("3D registration from the true step, 200 m tube (one line per seed)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIGURE)


COLUMNS = ["variant (pipeline; sensors: a new run)", "σ a step (°)", "end sum (°)"]  # the mean: in the data


def table(rows: list[dict]) -> list[list[str]]:
    """One row per variant, the pipeline's first: mean ± std over the seeds."""
    out = []
    for variant in [*PIPELINES, *list(SENSORS)[1:]]:
        sel = [r for r in rows if r["variant"] == variant]
        if sel:
            name = variant if sel[0]["kind"] == "pipeline" else f"sensors: {variant}"
            figures = [mean_std([r[k] for r in sel], d) for k, d in (("sigma_deg", 3), ("sum_deg", 2))]
            out.append([name, *figures])
    return out


def main() -> None:
    parser = seeded_parser(__doc__)
    parser.set_defaults(seeds=3)
    parser.add_argument("--length", type=float, default=200.0, help="tube length (m)")
    args = parser.parse_args()
    jobs = [(sensors, seed, args.length) for seed in range(args.seeds) for sensors in SENSORS]
    rows = rows_of(run, jobs, args.workers)
    results = Results("registration", "Where the 3D registration's heading precision goes", ABOUT)
    results.table(COLUMNS, table(rows))
    results.note(f"Seeds 0–{args.seeds - 1}, {args.length:.0f} m tube; per seed in the data; figure: {FIGURE.name}.")
    results.data = [{k: v for k, v in r.items() if k != "cumulative_deg"} for r in rows]
    _figure(rows)
    results.save(STUDIES)


if __name__ == "__main__":
    main()
