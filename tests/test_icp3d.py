"""3D registration of whole sweeps (the 6-DoF graph's scan matcher)."""

import numpy as np
import pytest

from platoon_slam.config import Registration3DConfig
from platoon_slam.geometry import rotations, se3
from platoon_slam.registration.icp3d import Cloud3D, _subsample, register3d, surface_normals


def _tube(length=8.0, radius=1.5, bumps=True, spacing=0.03, seed=0):
    """Points on a tube along x (radius varying with angle and x, so every axis is fixed)."""
    rng = np.random.default_rng(seed)
    x, a = np.meshgrid(np.arange(-length / 2, length / 2, spacing), np.arange(0, 2 * np.pi, spacing / radius))
    r = radius + (0.15 * np.sin(3 * a) * np.cos(1.3 * x) + 0.1 * np.cos(2.1 * x + a) if bumps else 0.0)
    pts = np.column_stack([x.ravel(), (r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()])
    return pts + rng.normal(0, 0.002, pts.shape)


def _error(T, truth):
    d = se3.inverse(truth) @ T
    return np.linalg.norm(d[:3, 3]), np.degrees(np.linalg.norm(rotations.so3_log(d[:3, :3])))


TRUTH = se3.from_xyz_rpy(0.4, -0.05, 0.03, 0.01, -0.02, 0.05)  # T_target_source


def test_recovers_a_known_transform_from_a_perturbed_start():
    cfg = Registration3DConfig()
    target = _tube()
    source = se3.transform_points(se3.inverse(TRUTH), target)
    seed = TRUTH @ se3.from_xyz_rpy(0.08, 0.05, -0.04, 0.02, 0.02, -0.03)
    res = register3d(Cloud3D.prepare(source, cfg), Cloud3D.prepare(target, cfg), seed, cfg)
    metres, degrees = _error(res.T, TRUTH)
    assert res.settled(cfg) and res.fitness > 0.9
    assert metres < 0.005 and degrees < 0.1


def test_swapped_inputs_give_the_inverse():
    cfg = Registration3DConfig()
    target = _tube()
    source = se3.transform_points(se3.inverse(TRUTH), target)
    a, b = Cloud3D.prepare(source, cfg), Cloud3D.prepare(target, cfg)
    forward = register3d(a, b, np.eye(4), cfg).T
    backward = register3d(b, a, np.eye(4), cfg).T
    metres, degrees = _error(forward @ backward, np.eye(4))
    assert metres < 0.005 and degrees < 0.1


def test_a_smooth_straight_tube_leaves_its_axis_to_the_seed():
    cfg = Registration3DConfig()
    target = _tube(bumps=False)
    true_shift = se3.from_xyz_rpy(0.3, 0.0, 0.0, 0.0, 0.0, 0.0)  # along the axis: invisible
    source = se3.transform_points(se3.inverse(true_shift), target)
    seed = se3.from_xyz_rpy(0.1, 0.02, -0.02, 0.0, 0.0, 0.0)
    res = register3d(Cloud3D.prepare(source, cfg), Cloud3D.prepare(target, cfg), seed, cfg)
    # The information's weakest directions are the axis (translation x) and the roll about it.
    vals, vecs = np.linalg.eigh(res.information)
    weak = vecs[:, :2]
    assert np.linalg.norm(weak[3, :]) > 0.99 and np.linalg.norm(weak[0, :]) > 0.99
    assert vals[1] < 1e-4 * vals[-1]  # below weak_ratio: the solve leaves them alone
    # Across the axis the scans decide; along it the seed's 0.1 m is kept, not slid away.
    assert abs(res.T[1, 3]) < 0.003 and abs(res.T[2, 3]) < 0.003
    assert res.T[0, 3] == pytest.approx(0.1, abs=0.01)


def test_at_the_target_voxel_every_target_point_is_a_source_point():
    cloud = Cloud3D.prepare(_tube(), Registration3DConfig())
    assert len(cloud) == len(cloud.target)
    np.testing.assert_array_equal(np.sort(_subsample(cloud.target, 0.05)), cloud.source)  # what the pick gives


def test_the_source_keeps_the_point_nearest_each_voxel_centre():
    points = np.random.default_rng(3).uniform(-0.5, 0.5, (400, 3))
    voxel = 0.2
    cells = np.floor(points / voxel)
    expected = set()
    for cell in np.unique(cells, axis=0):  # brute force, one voxel at a time
        inside = np.flatnonzero(np.all(cells == cell, axis=1))
        expected.add(int(inside[np.argmin(np.linalg.norm(points[inside] - (cell + 0.5) * voxel, axis=1))]))
    assert set(_subsample(points, voxel).tolist()) == expected


def test_a_mirrored_scene_registers_to_the_mirrored_pose():
    """Nothing in the registration may prefer one side: mirrored left to right, the clouds give
    the mirrored result (a side preference turned range noise into a heading bias). Source
    voxels coarser than the target's, so that the source is picked from it."""
    cfg = Registration3DConfig(voxel=0.10)
    rng = np.random.default_rng(5)
    target = _tube()
    source = se3.transform_points(se3.inverse(TRUTH), _tube(seed=1))
    # noise along the beams from a sensor at the origin, as a range finder's
    source = source * (1 + rng.normal(0, 0.003, (len(source), 1)))
    mirror = np.diag([1.0, -1.0, 1.0, 1.0])
    seed = TRUTH @ se3.from_xyz_rpy(0.05, 0.03, -0.02, 0.01, 0.01, -0.02)
    res = register3d(Cloud3D.prepare(source, cfg), Cloud3D.prepare(target, cfg), seed, cfg)
    flipped = register3d(
        Cloud3D.prepare(source @ mirror[:3, :3], cfg),
        Cloud3D.prepare(target @ mirror[:3, :3], cfg),
        mirror @ seed @ mirror,
        cfg,
    )
    np.testing.assert_allclose(flipped.T, mirror @ res.T @ mirror, atol=1e-8)


def _wall_radius(x, a):
    return 1.5 + 0.15 * np.sin(1.1 * x) + 0.08 * np.cos(2 * a + 0.7 * x)


def _tilt_sweep(T_world_laser: np.ndarray, floor: float = -0.9, max_range: float = 4.0) -> np.ndarray:
    """A tilting laser's exact sweep (scan lines 5 degrees apart, as the robots' own) of a tube
    along x with curved walls (radius ``_wall_radius``) and a flat floor, in the laser frame:
    each beam's wall range by bisection, the floor's analytically."""
    tilt = np.radians(np.arange(-30.0, 90.1, 5.0))[:, None]
    beam = np.radians(np.arange(-120.0, 120.1, 0.5))[None, :]
    rays = np.stack([np.cos(beam) * np.cos(tilt), np.sin(beam) + 0 * tilt, np.cos(beam) * np.sin(tilt)], -1)
    R, o = T_world_laser[:3, :3], T_world_laser[:3, 3]
    d = rays.reshape(-1, 3) @ R.T
    near, far = np.zeros(len(d)), np.full(len(d), max_range + 1.0)
    for _ in range(50):
        mid = (near + far) / 2
        p = o + mid[:, None] * d
        out = np.hypot(p[:, 1], p[:, 2]) > _wall_radius(p[:, 0], np.arctan2(p[:, 2], p[:, 1]))
        far, near = np.where(out, mid, far), np.where(out, near, mid)
    with np.errstate(divide="ignore"):
        s = np.minimum(far, np.where(d[:, 2] < 0, (floor - o[2]) / d[:, 2], np.inf))
    keep = s < max_range
    return (s[keep, None] * d[keep]) @ R


def test_steps_along_a_curved_tube_register_without_the_tangent_plane_bias():
    """The next sweep sees the walls ahead from closer, and a wall point between the last
    sweep's sparse far lines lies off the tangent plane at its nearest target point by the
    wall's curvature: point-to-plane ICP ends short along the tube and turned (in the simulated
    tube: -0.04 degrees of pitch every step). Both points' normals cancel most of that."""
    cfg = Registration3DConfig()
    metres, degrees = [], []
    for x0, turn_deg in zip(np.arange(0.0, 6.0, 0.75), [1.0, -2.0, 0.5, -1.0, 2.0, 0.0, -0.5, 1.5]):
        T0 = se3.from_xyz_rpy(x0, 0.1, -0.5, 0.0, np.radians(0.3), 0.0)
        T1 = se3.from_xyz_rpy(x0 + 0.85, 0.12, -0.5, 0.0, np.radians(-0.2), np.radians(turn_deg))
        truth = se3.inverse(T0) @ T1
        res = register3d(Cloud3D.prepare(_tilt_sweep(T1), cfg), Cloud3D.prepare(_tilt_sweep(T0), cfg), truth, cfg)
        assert res.settled(cfg)
        m, d = _error(res.T, truth)
        metres.append(m)
        degrees.append(d)
    # point-to-plane on the same steps: 3.5 mm and 0.051 degrees
    assert np.mean(metres) < 0.001 and np.mean(degrees) < 0.04


def test_points_along_a_scan_line_get_no_normal_and_a_corner_none_either():
    line = np.column_stack([np.linspace(0, 2, 200), np.zeros(200), np.zeros(200)])
    _, ok = surface_normals(line, 0.3, 0.05, 1.0)
    assert not ok.any()
    g = np.arange(-1, 1, 0.05)
    floor = np.array([[x, y, 0.0] for x in g for y in g])
    wall = np.array([[x, 1.0, z] for x in g for z in np.arange(0, 1, 0.05)])
    normals, ok = surface_normals(np.vstack([floor, wall]), 0.3, 0.05, 0.02)
    centre = np.linalg.norm(floor[:, :2], axis=1) < 0.5
    assert ok[: len(floor)][centre].all()
    np.testing.assert_allclose(np.abs(normals[: len(floor)][centre][:, 2]), 1.0, atol=1e-6)
    near_corner = np.abs(floor[:, 1] - 1.0) < 0.06
    assert not ok[: len(floor)][near_corner].any()


def test_consecutive_simulated_sweeps_register_without_the_scan_line_bias(tmp_path):
    """Tilt sweeps are stacks of scan lines fixed to the robot. Normals from k nearest
    neighbours describe the lines and pull consecutive sweeps toward zero motion (3 cm per
    0.85 m step with small_gicp's GICP); ours must be unbiased against ground truth."""
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.run import simulate

    bag = tmp_path / "tube.mcap"
    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 24.0}}), bag)
    result = map_recording(bag, MappingConfig.model_validate({"method": "graph", "graph": {"dof": 6}}))
    with Recording(bag) as rec:
        gt = associate(np.array([c.stamp for c in result.cycles]), *ground_truth_poses(rec, "lead"))
    errors = []
    for t, c in enumerate(result.cycles):
        if c.measured.reg3d is not None and c.measured.reg3d_used:
            errors.append((se3.inverse(se3.inverse(gt[t - 1]) @ gt[t]) @ c.measured.reg3d.T)[:3, 3])
    errors = np.array(errors)
    assert len(errors) >= 0.8 * (len(result.cycles) - 1)
    assert abs(errors[:, 0].mean()) < 0.005  # along the direction of travel: no shortening
    assert np.abs(errors).mean(axis=0).max() < 0.02
