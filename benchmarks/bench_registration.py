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
their true poses (an ideal local map).
"""

from __future__ import annotations

import math
import tempfile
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
# name: (registration overrides, local map sweeps, first point per voxel, exact normals)
PIPELINES = {
    "default": ({}, 0, False, False),
    "point-to-plane (before)": ({"objective": "point-to-plane"}, 0, False, False),
    "0.10 m source voxels": ({"voxel": 0.10}, 0, False, False),
    "0.10 m, first point per voxel (before)": ({"voxel": 0.10}, 0, True, False),
    "exact normals": ({}, 0, False, True),
    "local map of 3": ({}, 3, False, False),
    "local map of 3, 0.30 m normals": ({"normal_radius": 0.30}, 3, False, False),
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
    """Each cycle's sweep as the mapper prepares it (garbage and robots dropped; the follower
    where it truly is) and the lead's true pose."""
    from platoon_slam.config import MappingConfig
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.geometry import se2, se3
    from platoon_slam.mapper.sweep import without_garbage, without_robots
    from platoon_slam.mounts import T_base_tilt

    cfg = MappingConfig()
    T_base = T_base_tilt(cfg.platform)
    with Recording(bag) as rec:
        lead, follower = ground_truth_poses(rec, cfg.lead), ground_truth_poses(rec, cfg.follower)
        for cycle in read_cycles(rec, cfg.lead, cfg.follower):
            TL, TF = (associate(np.array([cycle.stamp]), *gt)[0] for gt in (lead, follower))
            rel = se3.inverse(TF) @ TL
            T_F_L = se2.from_xytheta(rel[0, 3], rel[1, 3], math.atan2(rel[1, 0], rel[0, 0]))
            yield TL, without_robots(without_garbage(cycle, cfg, T_base)[0], cfg, T_F_L)


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _heading_errors(sweeps: list, pipeline: str, mesh=None) -> np.ndarray:
    """Each step's registered heading minus the true one (rad)."""
    import platoon_slam.registration.icp3d as icp3d
    from platoon_slam.config import MappingConfig
    from platoon_slam.geometry import se3
    from scipy.spatial import cKDTree

    overrides, local, first, exact = PIPELINES[pipeline]
    cfg = MappingConfig().registration.model_copy(update=overrides)
    pick = icp3d._subsample
    if first:
        icp3d._subsample = _first_per_voxel
    faces = cKDTree(mesh.triangles_center) if exact else None
    try:
        clouds = []
        for T, points in sweeps:
            cloud = icp3d.Cloud3D.prepare(points, cfg)
            if faces is not None:  # the normal of the mesh face nearest each point
                _, face = faces.query(se3.transform_points(T, cloud.target))
                cloud.normals = mesh.face_normals[face] @ T[:3, :3]
            clouds.append(cloud)
        errors = []
        for t in range(1, len(sweeps)):
            T0, T1 = sweeps[t - 1][0], sweeps[t][0]
            target = clouds[t - 1]
            if local:
                merged = [se3.transform_points(se3.inverse(T0) @ T, p) for T, p in sweeps[max(0, t - local) : t]]
                target = icp3d.Cloud3D.prepare(np.vstack(merged), cfg)
            reg = icp3d.register3d(clouds[t], target, se3.inverse(T0) @ T1, cfg)
            errors.append((_yaw(T0 @ reg.T) - _yaw(T1) + math.pi) % (2 * math.pi) - math.pi)
        return np.array(errors)
    finally:
        icp3d._subsample = pick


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
