"""Ray casting against analytic shapes, and the laser's noise model against its configuration."""

import numpy as np
import pytest
import trimesh

from platoon_slam.config import LaserConfig
from platoon_slam.geometry import rotations, se3
from platoon_slam.simulation.raycast import RayCaster, cast_all
from platoon_slam.simulation.sensors import LaserModel


def _fan(n=683, fov=np.radians(240)):
    a = np.linspace(-fov / 2, fov / 2, n)
    return a, np.column_stack([np.cos(a), np.sin(a), np.zeros(n)])


def test_plane_ranges_exact():
    plane = trimesh.creation.box(
        extents=(0.1, 40, 40), transform=trimesh.transformations.translation_matrix((2.05, 0, 0))
    )
    a, dirs = _fan()
    front = np.abs(a) < np.radians(80)
    d, cos_inc = RayCaster(plane).cast(np.zeros((front.sum(), 3)), dirs[front], 100)
    np.testing.assert_allclose(d, 2.0 / np.cos(a[front]), atol=1e-3)
    np.testing.assert_allclose(cos_inc, np.cos(a[front]), atol=1e-6)  # angle of incidence
    # Rays pointing away from the plane miss.
    back = RayCaster(plane).distances(np.zeros((1, 3)), np.array([[-1.0, 0, 0]]), 100)
    assert np.isinf(back[0])


def test_box_corridor_ranges_exact():
    # A corridor 2 m wide along x (walls at y = +-1), seen from (0, 0.3).
    walls = [
        trimesh.creation.box(
            extents=(100, 0.2, 3), transform=trimesh.transformations.translation_matrix((0, s * 1.1, 1.5))
        )
        for s in (1, -1)
    ]
    caster_list = [RayCaster(w) for w in walls]
    a, dirs = _fan()
    sel = np.abs(np.sin(a)) > 0.05
    origin = np.array([0.0, 0.3, 1.0])
    d, _ = cast_all(caster_list, np.tile(origin, (sel.sum(), 1)), dirs[sel], 1e3)
    expected = np.where(np.sin(a[sel]) > 0, 0.7 / np.sin(a[sel]), -1.3 / np.sin(a[sel]))
    np.testing.assert_allclose(d, expected, atol=1e-3)


def test_cylinder_ranges_exact():
    radius = 1.5
    cyl = trimesh.creation.cylinder(radius=radius, height=10, sections=2048)
    a, dirs = _fan(361, np.radians(360))
    origin = np.array([0.4, -0.2, 0.0])
    d = RayCaster(cyl).distances(np.tile(origin, (len(a), 1)), dirs, 10)
    # Analytic: |o + t u| = R  =>  t = -o.u + sqrt((o.u)^2 - |o|^2 + R^2)
    ou = dirs[:, :2] @ origin[:2]
    expected = -ou + np.sqrt(ou**2 - origin[:2] @ origin[:2] + radius**2)
    # The 2048-gon lies inside the circle by at most R(1 - cos(pi/2048)) = 1.8 um.
    np.testing.assert_allclose(d, expected, atol=1e-3)


def test_far_from_origin_keeps_millimetres():
    # A 1 km world: float32 Embree still gives mm ranges thanks to the local origin.
    wall = trimesh.creation.box(
        extents=(0.1, 10, 10), transform=trimesh.transformations.translation_matrix((1002.05, 500, 0))
    )
    other = trimesh.creation.box(extents=(1, 1, 1))
    caster = RayCaster([wall, other])
    d = caster.distances(np.array([[1000.0, 500.0, 0.0]]), np.array([[1.0, 0, 0]]), 10)
    assert abs(d[0] - 2.0) < 1e-3


def _laser(**kw):
    base = dict(dropout_probability=0.0, mixed_pixel_probability=0.0, range_resolution=0.0)
    base.update(kw)
    return LaserModel(LaserConfig(**base), np.random.default_rng(1))


@pytest.mark.parametrize("true_range", [0.5, 2.0, 3.5])
def test_percent_noise_statistics(true_range):
    laser = _laser(noise="percent", noise_percent=3.0)
    n = 200_000
    r = laser.measure(np.full(n, true_range), np.ones(n), np.full(n, true_range), np.full(n, true_range))
    r = r[np.isfinite(r)]
    assert abs(r.mean() - true_range) < 0.001
    # sigma = 3 % of range (the paper's figure); sampling error of the std at n=2e5 is ~0.2 %.
    assert r.std() == pytest.approx(0.03 * true_range, rel=0.01)


def _spread(laser, true_range, n=100_000):
    return laser.measure(np.full(n, true_range), np.ones(n), np.full(n, true_range), np.full(n, true_range))


def test_datasheet_noise_statistics_and_quantisation():
    laser = _laser(noise="datasheet", range_resolution=0.001)
    near, far = _spread(laser, 0.6), _spread(laser, 3.0)
    assert near.std() == pytest.approx(0.010, rel=0.02)  # 10 mm below 1 m
    assert far.std() == pytest.approx(0.030, rel=0.02)  # 1 % of range above
    np.testing.assert_allclose(near * 1000, np.round(near * 1000), atol=1e-6)  # whole millimetres


def test_urg04lx_noise_statistics():
    laser = _laser(noise="urg04lx")
    for true_range in (0.5, 2.0, 3.8):
        assert _spread(laser, true_range).std() == pytest.approx(0.001 + 0.0012 * true_range, rel=0.02)


def test_no_return_limits_dropouts_and_grazing():
    laser = _laser(noise="none", dropout_probability=0.05, max_incidence_deg=80.0)
    n = 100_000
    r = laser.measure(np.full(n, 2.0), np.ones(n), np.full(n, 2.0), np.full(n, 2.0))
    assert np.mean(np.isinf(r)) == pytest.approx(0.05, abs=0.003)
    beyond = laser.measure(
        np.array([4.5, np.inf, 0.01]), np.ones(3), np.array([4.5, np.inf, 0.01]), np.array([4.5, np.inf, 0.01])
    )
    assert beyond[0] == np.inf and beyond[1] == np.inf and beyond[2] == -np.inf  # REP-117
    grazing = laser.measure(np.array([2.0, 2.0]), np.cos(np.radians([85.0, 60.0])), np.full(2, 2.0), np.full(2, 2.0))
    assert np.isinf(grazing[0]) and np.isfinite(grazing[1])


def test_mixed_pixels_lie_between_surfaces():
    laser = _laser(noise="none", mixed_pixel_probability=1.0)
    n = 10_000
    r = laser.measure(np.full(n, 1.0), np.ones(n), np.full(n, 1.0), np.full(n, 3.0))
    assert np.all((r >= 1.0) & (r <= 3.0))
    assert np.mean((r > 1.05) & (r < 2.95)) > 0.9  # phantom points in the gap, as real URGs give


def test_laser_scan_of_a_wall_through_the_model():
    # The whole chain: a wall 1.5 m ahead, laser pitched up 10 degrees about -y.
    wall = trimesh.creation.box(
        extents=(0.1, 20, 20), transform=trimesh.transformations.translation_matrix((1.55, 0, 0))
    )
    laser = _laser(noise="none")
    tilt = np.radians(10)
    pose = se3.from_rt(rotations.rot_y(-tilt), [0, 0, 0])
    centre, cos_inc, _, _ = laser.true_ranges([RayCaster(wall)], pose)
    front = np.abs(laser.angles) < np.radians(60)
    expected = 1.5 / (np.cos(laser.angles[front]) * np.cos(tilt))
    np.testing.assert_allclose(centre[front], expected, atol=1e-3)
